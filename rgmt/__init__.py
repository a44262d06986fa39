"""rgmt: robust, general whole-body motion tracking for the Unitree G1, as TorchRL components."""

__version__ = "0.1.0"


def __getattr__(name: str):
    # rgmt.load_policy without importing torch at `import rgmt`
    if name == "load_policy":
        from rgmt.policy import load_policy

        return load_policy
    raise AttributeError(f"module 'rgmt' has no attribute {name!r}")


__all__ = ["load_policy", "__version__"]
