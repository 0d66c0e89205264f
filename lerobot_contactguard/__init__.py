"""ContactGuard: a pre-contact execution monitor for chunked LeRobot policies."""

__version__ = "0.1.0"
