"""perimeter: room perimeter estimation from a posed camera stream (DeepPerimeter)."""

__version__ = '0.1.0'
