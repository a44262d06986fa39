"""Deployment without the training stack: numpy + onnxruntime + mujoco only.

Nothing in this package imports torch, torchrl or tensordict, so the files here are what a
person driving a robot (or a plain MuJoCo sim-to-sim check) needs besides the exported ONNX
policy and its metadata (written by ``recipes/export_onnx.py``).
"""
