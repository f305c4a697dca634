"""aoctl: declarative experiment runner for predictive wavefront control in adaptive optics."""

__version__ = "0.1.0"
