"""Numerical study of f(t) = h(t) - sqrt(g(t)): the paper's root-count claims (Sect. 3.2).

The paper's search counts rest on three observations: (a) the number of roots of f drops
with every differentiation (in the form used: at most 1 root of f''', 2 of f'', 3 of f'
per interval where g > 0), (b) f' has at most 3 roots per interval, (c) of three roots
the middle one is a maximum of f. This subpackage counts those roots with certainty and
at scale:

- `count_polys`, `count_cases`: certified counts (exact rational arithmetic: float64
  proposals certified by Descartes tests, Sturm sequences as fallback) per interval;
- `check_case`, `check_cases`: a vmappable JAX checker with lower and upper bounds;
- `DISTRIBUTIONS`, `sample`: case distributions that look for trouble;
- `adversarial_search`: optimistix maximisation of a smooth root-count surrogate;
- `StudyConfig`, `run_study`: the chunked, resumable, sharded large run and its report
  (`chunks_on_file`: how far a run folder got; `counterexample_cases`: a report's
  counterexamples as cases);
- `kernel_errors`: does `tubejax.intersect` find the true nearest hit (dense reference)?
  `reference_case`: that dense reference for one case in JAX (vmappable, the large run's);
- `Cases`, `load_cases`, `save_cases`: (ray, quadratic sub-segment) case files.
"""

from ._cases import Cases as Cases, load_cases as load_cases, ray_space_case as ray_space_case, save_cases as save_cases
from ._certified import CaseCount as CaseCount, IntervalCount as IntervalCount, count_cases as count_cases, count_polys as count_polys
from ._checker import check_case as check_case, check_cases as check_cases
from ._distributions import DISTRIBUTIONS as DISTRIBUTIONS, sample as sample
from ._adversarial import adversarial_search as adversarial_search
from ._reference import kernel_errors as kernel_errors, reference_case as reference_case
from ._config import StudyConfig as StudyConfig
from ._report import counterexample_cases as counterexample_cases, deterministic as deterministic
from ._resume import chunks_on_file as chunks_on_file
from ._runner import run as run_study  # noqa: F401  (re-exported under this name)
from ._files import count_case_file as count_case_file, provenance as provenance
