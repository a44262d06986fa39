"""rgmt: robust, general whole-body motion tracking for the Unitree G1, as TorchRL components."""

__version__ = "0.1.0"
