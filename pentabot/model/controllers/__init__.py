"""Classical baselines (PID, model-based field inversion) and the ONNX policy.

All of them implement pentabot.model.controller.Controller.
"""
