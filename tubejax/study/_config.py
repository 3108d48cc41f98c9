"""What a large study run computes: `StudyConfig`, and which cases chunk i holds.

A run's report is a pure function of its configuration: chunk i draws `chunk` cases from
distribution `distributions[i % D]` with key `fold_in(key(seed), i)`. How the run is
executed (devices, worker processes, interruptions) is not part of it.
"""

from __future__ import annotations

import dataclasses
import math

from ._checker import DEPTH, GRID
from ._distributions import DISTRIBUTIONS


@dataclasses.dataclass(frozen=True)
class StudyConfig:
    """What a study run computes; the result is a pure function of these fields.

    `verify`: checker-certain cases recounted exactly per chunk (to measure the checker);
    `confirm`: claim violations recounted exactly per chunk; `kernel_sample`: random cases
    per chunk compared with the dense reference (`kernel_check` off skips that stage);
    `examples`: counterexamples kept per kind of violation.
    """

    cases: int = 100_000_000
    distributions: tuple = tuple(DISTRIBUTIONS)
    seed: int = 0
    chunk: int = 65536
    grid: int = GRID
    depth: int = DEPTH
    verify: int = 8
    confirm: int = 64
    kernel_sample: int = 1024
    kernel_check: bool = True
    examples: int = 2

    def __post_init__(self):
        object.__setattr__(self, "distributions", tuple(self.distributions))
        if self.cases < 1 or self.chunk < 1:
            raise ValueError(f"cases and chunk must be positive, got {self.cases} and {self.chunk}")
        unknown = [d for d in self.distributions if d not in DISTRIBUTIONS]
        if unknown or not self.distributions:
            raise ValueError(f"unknown distribution(s) {unknown}; known: {', '.join(DISTRIBUTIONS)}")
        if self.verify < 0 or self.confirm < 0 or self.kernel_sample < 0 or self.examples < 0 or self.grid < 2 or self.depth < 0:
            raise ValueError("verify, confirm, kernel_sample and examples must be >= 0, grid >= 2, depth >= 0")

    @property
    def n_chunks(self) -> int:
        return math.ceil(self.cases / self.chunk)

    def distribution(self, index: int) -> str:
        """The distribution chunk `index` draws from."""
        return self.distributions[index % len(self.distributions)]

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["distributions"] = list(self.distributions)
        return d
