"""Deep-RL training of the levitation policy.

SB3 on the batched simulator, curriculum, run folders, ONNX export, experiments.
"""
