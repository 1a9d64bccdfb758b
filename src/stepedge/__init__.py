"""stepedge: volume transport parameters from step-edge photographs (Elek et al. 2021)."""

__version__ = "0.1.0"
__all__ = ["__version__"]
