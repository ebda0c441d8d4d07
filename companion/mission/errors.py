"""What is wrong with a mission or obstacle file, as data.

A :class:`MissionProblem` is one problem: the file, the 1-based line, the field path
(``path.circle.radius_m``, ``obstacles[2].centre``) and a message; :class:`MissionError` (a
``ValueError``) carries every problem of a load, and its ``str`` lists them one per line as
``FILE:LINE: FIELD: message``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence


@dataclass(frozen=True)
class MissionProblem:
    """One thing wrong in a mission or obstacle file: where (file, 1-based line, field path) and a
    message saying what is wrong and what is allowed.  Problems about a whole file (it cannot be
    read, it is empty) are on line 1 with the field ``(file)`` or ``(top level)``."""

    file: str
    line: int
    field: str
    message: str

    def __str__(self) -> str:
        return f"{self.file}:{self.line}: {self.field}: {self.message}"


class MissionError(ValueError):
    """A mission or obstacle file that cannot be flown; ``problems`` lists every problem found."""

    def __init__(self, problems: Sequence[MissionProblem]):
        self.problems = list(problems)
        super().__init__("\n".join(str(p) for p in self.problems))
