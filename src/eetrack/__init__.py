"""eetrack: markerless 3D human motion capture by tracking end-effectors in multi-view video."""

__version__ = "0.1.0"
