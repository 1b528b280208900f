"""Errors raised by msgs_py conversions."""

from __future__ import annotations


class MessageFormatError(ValueError):
    """A ROS message is malformed; ``field`` names the offending message field."""

    def __init__(self, field: str, problem: str) -> None:
        self.field = field
        self.problem = problem
        super().__init__(f"malformed message: field '{field}': {problem}")
