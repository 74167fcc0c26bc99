"""Classical baselines (PID, model-based field inversion) and the ONNX policy, all behind pentabot.model.controller.Controller."""
