"""ustar: physics-informed, uncertainty-aware learning of fixed-wing UAV flight dynamics."""

__version__ = "0.1.0"
