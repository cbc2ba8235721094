"""Exceptions of the core. Each message says what was wrong and what to do."""


class PerimeterError(Exception):
    """Base class of every error raised by the perimeter core."""


class InputError(PerimeterError, ValueError):
    """Bad input data (image, depth, pose, cloud, bag): the message names the problem."""


class BagError(PerimeterError):
    """A bag cannot be read or written, or lacks the topics the graph needs."""


class ModelError(PerimeterError):
    """A model file is missing, corrupt or incompatible."""


class ConfigError(PerimeterError, ValueError):
    """A configuration value is out of range or inconsistent."""
