"""pentabot.model: the shared model of the rig that the simulator, the host and training all
import: scenarios (geometry, coils, ball, camera), the dipole field and hold currents, the
observation builder, action remapping, the velocity estimator, target sequences, the paper's
metrics, and the controller interface with its controllers (PID, model-based, ONNX policy)."""
