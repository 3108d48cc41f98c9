"""The large root study: chunked, resumable, sharded across devices, with a progress bar.

`run(config, out)` processes `config.n_chunks` chunks of `config.chunk` cases; chunk i
draws from distribution `config.distributions[i % D]` with key `fold_in(key(seed), i)`, so
every chunk is a pure function of (config, i). Per chunk:

1. sample the cases and find the g > 0 intervals (`g_roots`, `real_intervals`) on all
   devices (`jax.sharding`, one mesh axis "cases");
2. run the checker's `interval_check` on the occupied interval slots only (compacted on
   the host, padded to a multiple of the device count), again sharded;
3. on the host: recount exactly (`_certified`) every case with an interval whose checker
   bounds disagree, plus `config.verify` random cases whose bounds agree (to measure the
   checker), the first examples of each violated claim and the chunk's worst cases;
4. append one JSON line to `out/chunks.jsonl` (flushed and fsynced).

An interrupted run loses at most the chunk in progress: `run` again with the same config
and folder skips the chunks on file (a torn last line is dropped) and the report, built
from the chunk lines alone in chunk order, is identical to that of an uninterrupted run.
With `jax.distributed` initialised the same code runs over every process's devices;
process 0 writes the files.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from pathlib import Path

import jax
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec

from ..io import atomic_write
from .._intersect import chord_extremes, g_coefficients, g_roots, ray_space, real_intervals
from .._paper_scheme import paper_extremes
from ._cases import Cases, save_cases
from ._certified import count_polys, require_x64
from ._checker import DEPTH, G_ITERATIONS, GRID, interval_check
from ._distributions import DISTRIBUTIONS, sample
from ._tally import KINDS, NAMES, Rows, add_cases, add_rows, empty_tally, merge, rows_from_check, rows_from_exact, searches, violation_mask

CHUNKS_FILE = "chunks.jsonl"
CONFIG_FILE = "config.json"
REPORT_FILE = "report.json"
COUNTEREXAMPLES_FILE = "counterexamples.npz"


@dataclasses.dataclass(frozen=True)
class StudyConfig:
    """What a study run computes; the result is a pure function of these fields."""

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
            raise ValueError("verify, confirm and examples must be >= 0, grid >= 2, depth >= 0")

    @property
    def n_chunks(self) -> int:
        return math.ceil(self.cases / self.chunk)

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["distributions"] = list(self.distributions)
        return d


def _mesh():
    """One mesh axis over every device; "Auto" so plain sharding constraints apply."""
    return jax.make_mesh((jax.device_count(),), ("cases",), axis_types=(jax.sharding.AxisType.Auto,))


def _host(x) -> np.ndarray:
    """A (possibly multi-process sharded) array as one numpy array on every process."""
    if jax.process_count() > 1:  # pragma: no cover - needs several processes
        from jax.experimental import multihost_utils

        return np.asarray(multihost_utils.process_allgather(x, tiled=True))
    return np.asarray(x)


#: Interval rows per device and call of the checker stage (fixed: compiled once).
_BLOCK = 16384

#: Cases per device and call of the kernel-versus-reference stage.
_KBLOCK = 1024
#: Kernel settings compared with the dense reference: (label, bisection iterations,
#: distance tolerance relative to the segment's ray-space scale beyond which a hit counts
#: as wrong, dtype): the renderer's setting, a fine one that leaves only structural
#: misses, and the renderer's setting in float32 (the precision of the GLSL twin).
KERNEL_CHECKS = (("iterations_10", 10, 1e-3, "float64"), ("iterations_40", 40, 1e-6, "float64"), ("float32_iterations_10", 10, 1e-3, "float32"))

#: The minimum strategies compared with the dense reference (`tubejax.intersect`'s
#: `extremes`): the kernel's, and the paper's scheme under the same pipeline.
STRATEGIES = {"kernel": chord_extremes, "paper": paper_extremes}

_STAGE1: dict = {}
_STAGE2: dict = {}
_STAGE3: dict = {}


def _stage1(dist: str, n: int):
    """Jitted: key -> (cases, h, g, a, b, a_open, b_open, ok), sharded over the cases."""
    mesh = _mesh()
    k = (dist, n, mesh.devices.size)
    if k not in _STAGE1:
        shard = NamedSharding(mesh, PartitionSpec("cases"))

        def one(o, d, c, r):
            q, rr, _, _, _ = ray_space(o, d, c, r)
            h, g = g_coefficients(q, rr)
            roots, valid = g_roots(g, G_ITERATIONS)
            a, b, ao, bo, ok = real_intervals(g, roots, valid)
            return h, g, a, b, ao & ok, bo & ok, ok

        def fn(key):
            cases = jax.lax.with_sharding_constraint(sample(dist, key, n), shard)
            return cases, jax.vmap(one)(cases.origin, cases.direction, cases.control, cases.control_radius)

        _STAGE1[k] = jax.jit(fn, out_shardings=shard)
    return _STAGE1[k]


def _stage2(grid: int, depth: int):
    mesh = _mesh()
    k = (grid, depth, mesh.devices.size)
    if k not in _STAGE2:
        shard = NamedSharding(mesh, PartitionSpec("cases"))
        fn = jax.vmap(lambda h, g, a, b, ao, bo: interval_check(h, g, a, b, ao, bo, grid, depth))
        _STAGE2[k] = (jax.jit(fn, in_shardings=shard, out_shardings=shard), shard)
    return _STAGE2[k]


def _stage3():
    """Jitted: cases -> kernel distances for `KERNEL_CHECKS` and the dense reference."""
    mesh = _mesh()
    k = mesh.devices.size
    if k not in _STAGE3:
        from .._intersect import intersect
        from ._reference import reference_case

        shard = NamedSharding(mesh, PartitionSpec("cases"))

        def one(o, d, c, r):
            hits, fixed = [], []
            for _, it, _, dtype in KERNEL_CHECKS:
                args = [x.astype(dtype) for x in (o, d, c, r)]
                for out, extremes in ((hits, STRATEGIES["kernel"]), (fixed, STRATEGIES["paper"])):
                    k = intersect(*args, iterations=it, extremes=extremes)
                    out.append((k.hit, k.distance.astype(o.dtype)))
            ref_hit, ref_dist, scale = reference_case(o, d, c, r)
            return hits, fixed, ref_hit, ref_dist, scale

        _STAGE3[k] = (jax.jit(jax.vmap(one), in_shardings=shard, out_shardings=shard), shard)
    return _STAGE3[k]


def kernel_check(cases: Cases, ids) -> dict:
    """Kernel hits versus the dense reference on cases `ids`: per setting of
    `KERNEL_CHECKS`, the relative errors (inf where hit and miss disagree)."""
    ids = np.asarray(ids, np.int64)
    if not len(ids):
        return {(name, label): np.zeros(0) for label, *_ in KERNEL_CHECKS for name in ("kernel", "paper")}
    fn, shard = _stage3()
    step = _KBLOCK * jax.device_count()
    m = -(-len(ids) // step) * step
    idx = np.concatenate([ids, np.repeat(ids[:1], m - len(ids))])
    parts = []
    for lo in range(0, m, step):
        sel = idx[lo : lo + step]
        args = [jax.device_put(np.asarray(getattr(cases, f))[sel], shard) for f in ("origin", "direction", "control", "control_radius")]
        parts.append(jax.tree_util.tree_map(_host, fn(*args)))
    kern, fixed, ref_hit, ref_dist, scale = jax.tree_util.tree_map(lambda *xs: np.concatenate(xs)[: len(ids)], *parts)
    out = {}
    for (label, *_), (k_hit, k_dist), (p_hit, p_dist) in zip(KERNEL_CHECKS, kern, fixed):
        for name, hit, dist in (("kernel", k_hit, k_dist), ("paper", p_hit, p_dist)):
            out[(name, label)] = np.where(hit & ref_hit, np.abs(dist - ref_dist) / scale, np.where(hit == ref_hit, 0.0, np.inf))
    return out


class _SlotCheck:
    """Checker output scattered back to (case, slot) arrays, like `_checker.Check`."""

    def __init__(self, ok, a_open, b_open, n):
        self.ok = ok
        self.a_open = a_open
        self.b_open = b_open
        self.lower = np.zeros((n, 3, 5), np.int64)
        self.upper = np.zeros((n, 3, 3), np.int64)
        self.rising = np.zeros((n, 3, 2), np.int64)
        self.start_positive = np.zeros((n, 3, 2), bool)
        self.certain = np.ones((n, 3), bool)


def check_chunk(config: StudyConfig, index: int):
    """Device part of one chunk: (host `Cases`, h, g, `_SlotCheck`)."""
    dist = config.distributions[index % len(config.distributions)]
    key = jax.random.fold_in(jax.random.key(config.seed), index)
    cases, (h, g, a, b, ao, bo, ok) = _stage1(dist, config.chunk)(key)
    cases = Cases(*(_host(x) for x in (cases.origin, cases.direction, cases.control, cases.control_radius)))
    h, g, a, b, ao, bo, ok = (_host(x) for x in (h, g, a, b, ao, bo, ok))
    ci, si = np.nonzero(ok)
    out = _SlotCheck(ok, ao, bo, config.chunk)
    if len(ci):
        fn, shard = _stage2(config.grid, config.depth)
        # Fixed-size blocks (the last one padded): one compilation for every chunk.
        step = _BLOCK * jax.device_count()
        m = -(-len(ci) // step) * step
        pad = lambda x: np.concatenate([x, np.repeat(x[:1], m - len(x), axis=0)])  # noqa: E731
        inputs = [pad(x) for x in (h[ci], g[ci], a[ci, si], b[ci, si], ao[ci, si], bo[ci, si])]
        parts = []
        for lo in range(0, m, step):
            args = [jax.device_put(x[lo : lo + step], shard) for x in inputs]
            parts.append([_host(x) for x in fn(*args)])
        lower, upper, rising, start, certain = (np.concatenate(p)[: len(ci)] for p in zip(*parts))
        out.lower[ci, si], out.upper[ci, si], out.rising[ci, si] = lower, upper, rising
        out.start_positive[ci, si], out.certain[ci, si] = start, certain
    return dist, cases, h, g, out


def _case_dict(cases: Cases, i: int) -> dict:
    return {f: np.asarray(getattr(cases, f))[i].tolist() for f in ("origin", "direction", "control", "control_radius")}


def _exact_counts(res) -> list:
    return [{n: iv.count(*_split(n)) for n in NAMES} | {"t0": iv.t0, "t1": iv.t1, "open0": iv.open0, "open1": iv.open1, "front1_kinds": iv.kinds("front", 1)} for iv in res.intervals]


def _split(name):
    return name[:-1], int(name[-1])


def process_chunk(config: StudyConfig, index: int) -> dict:
    """One chunk -> its JSON record (deterministic except the `wall_s` field)."""
    t_start = time.perf_counter()
    dist, cases, h, g, chk = check_chunk(config, index)
    n = config.chunk
    n_intervals = chk.ok.sum(axis=1)
    uncertain_cases = np.flatnonzero((~chk.certain & chk.ok).any(axis=1))
    exact = {int(i): count_polys(h[i], g[i]) for i in uncertain_cases}

    # Checker-certain cases with intervals: verify a few exactly, chosen reproducibly.
    rng = np.random.default_rng([config.seed, index])
    certain_cases = np.setdiff1d(np.flatnonzero(n_intervals > 0), uncertain_cases)
    verify = rng.choice(certain_cases, size=min(config.verify, len(certain_cases)), replace=False) if len(certain_cases) else []
    mismatch = []
    checker_rows = rows_from_check(certain_cases, chk)
    for i in sorted(int(v) for v in verify):
        res = count_polys(h[i], g[i])
        mine = checker_rows.select(checker_rows.case == i)
        theirs = rows_from_exact([i], [res])
        if len(mine) != len(theirs) or not np.array_equal(mine.counts, theirs.counts):
            mismatch.append({"case": i, "checker": mine.counts.tolist(), "exact": theirs.counts.tolist()})
            exact[i] = res
    def build_rows():
        replaced = np.array(sorted(exact), np.int64)
        return Rows.concat([checker_rows.select(~np.isin(checker_rows.case, replaced)), rows_from_exact(list(exact), list(exact.values()))])

    # Cases where a claim fails: recount up to `config.confirm` of them exactly (chosen
    # reproducibly) to confirm the checker's float64-bracketed violations.
    rows = build_rows()
    vmask = violation_mask(rows)
    flagged = np.unique(rows.case[np.any(np.stack(list(vmask.values())), axis=0)]) if len(rows) else np.zeros(0, np.int64)
    to_confirm = np.setdiff1d(flagged, np.array(sorted(exact), np.int64))
    if len(to_confirm) > config.confirm:
        to_confirm = np.sort(rng.choice(to_confirm, size=config.confirm, replace=False))
    confirmed = 0
    for i in (int(v) for v in to_confirm):
        res = count_polys(h[i], g[i])
        mine = checker_rows.select(checker_rows.case == i)
        theirs = rows_from_exact([i], [res])
        confirmed += len(mine) == len(theirs) and np.array_equal(mine.counts, theirs.counts) and np.array_equal(mine.middle_min, theirs.middle_min)
        exact[i] = res
    rows = build_rows()
    vmask = violation_mask(rows)
    replaced = np.array(sorted(exact), np.int64)
    # Exact recounts may find a different number of intervals than the kernel's g roots.
    ipc = n_intervals.copy()
    for i, res in exact.items():
        ipc[i] = len(res.intervals)

    tally = empty_tally()
    add_cases(tally, n, np.minimum(ipc, 3))
    add_rows(tally, rows)

    def certified_example(i, why):
        res = exact.get(i) or count_polys(h[i], g[i])
        return {"chunk": index, "case_index": int(i), "distribution": dist, "why": why, "case": _case_dict(cases, i), "exact": _exact_counts(res)}

    # Kernel versus the dense reference: on every case where a claim fails (the kernel's
    # search may miss the minimum there), and on a random sample of all cases (an
    # unbiased rate, including failures that have nothing to do with the claims).
    risk = np.union1d(np.unique(rows.case[np.any(np.stack(list(vmask.values())), axis=0)]) if len(rows) else [], replaced).astype(np.int64)
    sample_ids = np.sort(rng.choice(n, size=min(config.kernel_sample, n), replace=False)).astype(np.int64)
    ids = np.union1d(risk, sample_ids) if config.kernel_check else np.zeros(0, np.int64)
    errors = kernel_check(cases, ids)
    kernel = {}
    examples = {}
    for group, members in (("risk", risk), ("sample", sample_ids)):
        sel = np.isin(ids, members)
        kernel[group] = {"cases": int(sel.sum())}
        for label, _, tol, _ in KERNEL_CHECKS:
            for name in ("kernel", "paper"):
                err = errors[(name, label)][sel]
                wrong = ids[sel][err > tol]
                finite = err[np.isfinite(err)]
                kernel[group][f"{name}_{label}"] = {
                    "tolerance": tol,
                    "wrong_hits": len(wrong),
                    "hit_miss_disagreements": int(np.sum(np.isinf(err))),
                    "max_finite_error": float(finite.max()) if len(finite) else 0.0,
                }
                why = f"{name}_wrong_hit_{label}"
                for i in wrong[: config.examples]:
                    if all(e["case_index"] != int(i) for e in examples.get(why, [])):
                        examples.setdefault(why, []).append(certified_example(int(i), why) | {"kernel_group": group})

    for name, mask in vmask.items():
        ids = np.unique(rows.case[mask])[: config.examples]
        if len(ids):
            examples[name] = [certified_example(int(i), name) for i in ids]

    worst = {}
    front_s, back_s = searches(rows)
    metrics = {name: rows.counts[:, j] for j, name in enumerate(NAMES)} | {"searches_front": front_s, "searches_back": back_s}
    if len(rows):
        for name, col in metrics.items():
            j = int(np.argmax(col))
            worst[name] = {"value": int(col[j])} | certified_example(int(rows.case[j]), f"max {name}")

    # A few plain cases for the figures: the first with one and with two intervals.
    samples = {}
    for k in (1, 2, 3):
        ids = np.flatnonzero(ipc == k)
        if len(ids):
            samples[f"{k}_intervals"] = certified_example(int(ids[0]), f"first case with {k} interval(s)")

    record = {
        "chunk": index,
        "distribution": dist,
        "tally": tally,
        "checker": {
            "intervals": int(chk.ok.sum()),
            "uncertain_intervals": int((~chk.certain & chk.ok).sum()),
            "recounted_cases": len(uncertain_cases),
            "verified_cases": len(verify),
            "verify_mismatches": len(mismatch),
            "violating_cases": len(flagged),
            "violations_recounted": len(to_confirm),
            "violations_confirmed": int(confirmed),
            "mismatch_examples": mismatch[:4],
        },
        "kernel": kernel,
        "examples": examples,
        "worst": worst,
        "samples": samples,
        "wall_s": time.perf_counter() - t_start,
    }
    return record


# --- files -----------------------------------------------------------------------------


def _read_chunks(path: Path) -> dict:
    """Chunk records on file by index; a torn or unreadable line is dropped."""
    out = {}
    if not path.exists():
        return out
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
            out[int(rec["chunk"])] = rec
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            continue
    return out


def chunks_on_file(config: StudyConfig, out) -> int:
    """How many of `config`'s chunks folder `out` already holds (0 for a new folder)."""
    return sum(1 for k in _read_chunks(Path(out) / CHUNKS_FILE) if k < config.n_chunks)


def _writer() -> bool:
    return jax.process_index() == 0


def prepare(config: StudyConfig, out) -> dict:
    """Create or reopen the run folder; returns the chunk records already done."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg_path = out / CONFIG_FILE
    if cfg_path.exists():
        on_file = json.loads(cfg_path.read_text())
        try:  # fields added since that run take their defaults
            on_file = StudyConfig(**on_file).as_dict()
        except (TypeError, ValueError):
            pass
        if on_file != config.as_dict():
            raise ValueError(f"{out} holds a run with another configuration ({cfg_path}); use another output folder")
    elif _writer():
        with atomic_write(cfg_path, "w") as fh:
            json.dump(config.as_dict(), fh, indent=1)
    done = {k: v for k, v in _read_chunks(out / CHUNKS_FILE).items() if k < config.n_chunks}
    if _writer():  # rewrite without a torn last line, so appends start on a fresh line
        with atomic_write(out / CHUNKS_FILE, "w") as fh:
            for k in sorted(done):
                fh.write(json.dumps(done[k]) + "\n")
    return done


def run(config: StudyConfig, out, *, progress: bool = True, max_chunks: int | None = None) -> dict:
    """Run (or resume) a study in folder `out`; returns the report (also written there).

    `max_chunks` stops after that many new chunks (the run stays resumable); the report
    returned then covers the chunks done so far.
    """
    require_x64()
    from tqdm.auto import tqdm

    out = Path(out)
    done = prepare(config, out)
    todo = [i for i in range(config.n_chunks) if i not in done]
    if max_chunks is not None:
        todo = todo[:max_chunks]
    bar = tqdm(total=config.n_chunks * config.chunk, initial=len(done) * config.chunk, unit="case", unit_scale=True, disable=not progress, desc="root study")
    with open(out / CHUNKS_FILE, "a") as fh:
        for i in todo:
            rec = process_chunk(config, i)
            done[i] = rec
            if _writer():
                fh.write(json.dumps(rec) + "\n")
                fh.flush()
                os.fsync(fh.fileno())
            bar.update(config.chunk)
            bar.set_postfix(uncertain=rec["checker"]["uncertain_intervals"])
    bar.close()
    report = build_report(config, [done[k] for k in sorted(done)])
    if _writer():
        write_outputs(report, out)
    return report


# --- report ----------------------------------------------------------------------------


def _claims(tally: dict) -> dict:
    """Each claim of the paper with its verdict on the counted intervals."""

    def viol(names, kinds=KINDS):
        return {k: sum(tally["violations"][k][n] for n in names) for k in kinds}

    intervals = {k: sum(tally["hist"][k]["front1"]) for k in KINDS}
    out = {}
    spec = {
        "a_third_derivative_at_most_1_root": (["front3"], "f''' has at most one root per g>0 interval (the kernel's f''' search assumes it)"),
        "a_second_derivative_at_most_2_roots": (["front2", "back2"], "f'' has at most two roots per interval (front and back branch)"),
        "b_first_derivative_at_most_3_roots": (["front1", "back1"], "f' has at most three roots per interval (front and back branch)"),
    }
    for key, (names, text) in spec.items():
        v = viol(names)
        out[key] = {"claim": text, "holds": sum(v.values()) == 0, "holds_by_kind": {k: v[k] == 0 for k in KINDS}, "violating_intervals": v, "intervals": intervals}
    mm = {k: tally["middle_min"][k]["front"] + tally["middle_min"][k]["back"] for k in KINDS}
    three = {k: tally["three_roots"][k]["front"] + tally["three_roots"][k]["back"] for k in KINDS}
    out["c_middle_of_three_is_maximum"] = {
        "claim": "where f' has three roots in an interval, the middle one is a local maximum of f",
        "holds": sum(mm.values()) == 0,
        "holds_by_kind": {k: mm[k] == 0 for k in KINDS},
        "violating_intervals": mm,
        "intervals_with_three_roots": three,
    }
    return out


def _worst_searches(tally):
    out = {}
    for branch in ("front", "back"):
        best = 0
        for k in KINDS:
            h = tally["searches"][k][branch]
            nz = [i for i, c in enumerate(h) if c]
            best = max(best, nz[-1] if nz else 0)
        out[branch] = best
    return out


def _merge_kernel(a, b):
    """Sum of two kernel-check summaries (counts add, maximum errors take the maximum)."""
    if a is None:
        return json.loads(json.dumps(b))
    out = {}
    for k, v in a.items():
        if isinstance(v, dict):
            out[k] = _merge_kernel(v, b[k])
        elif k == "max_finite_error":
            out[k] = max(v, b[k])
        elif k == "tolerance":
            out[k] = v
        else:
            out[k] = v + b[k]
    return out


def build_report(config: StudyConfig, records: list) -> dict:
    """Aggregate chunk records (in chunk order) into the study report."""
    per = {}
    checker = {}
    kernel = {}
    examples, worst, samples = [], {}, {}
    for rec in records:
        d = rec["distribution"]
        kernel[d] = _merge_kernel(kernel.get(d), rec["kernel"])
        per[d] = merge(per[d], rec["tally"]) if d in per else rec["tally"]
        c = checker.setdefault(d, {k: 0 for k in rec["checker"] if k != "mismatch_examples"} | {"mismatch_examples": []})
        for k, v in rec["checker"].items():
            if k == "mismatch_examples":
                c[k] = (c[k] + v)[:8]
            else:
                c[k] += v
        for name, exs in rec["examples"].items():
            for ex in exs:
                examples.append(ex)
        for name, w in rec["worst"].items():
            if name not in worst or w["value"] > worst[name]["value"]:
                worst[name] = w
        for name, s in rec["samples"].items():
            samples.setdefault(name, s)
    total = None
    for t in per.values():
        total = t if total is None else merge(total, t)
    total = total or empty_tally()
    ck_total = {}
    for c in checker.values():
        for k, v in c.items():
            ck_total[k] = (ck_total.get(k, []) + v)[:8] if k == "mismatch_examples" else ck_total.get(k, 0) + v
    # Keep the examples bounded: per violated claim and distribution the first few.
    kept, seen = [], {}
    for ex in examples:
        key = (ex["why"], ex["distribution"])
        if seen.get(key, 0) < max(config.examples, 1):
            kept.append(ex)
            seen[key] = seen.get(key, 0) + 1
    claims = _claims(total)
    kernel_total = None
    for k in kernel.values():
        kernel_total = _merge_kernel(kernel_total, k)
    kernel_total = kernel_total or {}
    kernel_total["note"] = (
        "tubejax.intersect with the kernel's minimum strategy ('kernel', chord_extremes) and with the paper's scheme "
        "('paper', extremes=paper_extremes), float64 and float32, "
        "against a dense float64 reference minimum of f; 'risk': every case where a claim fails, 'sample': "
        "config.kernel_sample random cases per chunk; error relative to the segment's ray-space scale"
    )
    return {
        "study": "root counts of f = h - sqrt(g) per g>0 interval (paper Sect. 3.2)",
        "config": config.as_dict(),
        "chunks_done": len(records),
        "chunks_total": config.n_chunks,
        "cases": total["cases"],
        "claims": claims,
        "claims_false": [k for k, v in claims.items() if not v["holds"]],
        "paper_searches": {
            "g_claimed_worst": 7,
            "per_interval_claimed_worst": 5,
            "per_interval_worst_observed": _worst_searches(total),
            "definition": "per interval: roots of f''' + roots of f'' + minima among the roots of f' (front: f = h - sqrt(g); back: -h - sqrt(g))",
        },
        "total": total,
        "kernel": kernel_total,
        "per_distribution": {d: {"tally": per[d], "claims": _claims(per[d]), "checker": checker[d], "kernel": kernel[d]} for d in per},
        "checker": ck_total,
        "worst": worst,
        "counterexamples": kept,
        "samples": samples,
        "timing": {"wall_s": sum(r.get("wall_s", 0.0) for r in records), "cases_per_s": total["cases"] / max(sum(r.get("wall_s", 0.0) for r in records), 1e-9)},
    }


def counterexample_cases(report: dict):
    """All counterexamples of a report as `Cases` plus their labels."""
    exs = report["counterexamples"]
    if not exs:
        return None, []
    cases = Cases(*(np.array([e["case"][f] for e in exs], np.float64) for f in ("origin", "direction", "control", "control_radius")))
    labels = [f'{e["why"]} | {e["distribution"]} | chunk {e["chunk"]} case {e["case_index"]}' for e in exs]
    return cases, labels


def write_outputs(report: dict, out) -> None:
    out = Path(out)
    with atomic_write(out / REPORT_FILE, "w") as fh:
        json.dump(report, fh, indent=1)
    cases, labels = counterexample_cases(report)
    if cases is not None:
        save_cases(out / COUNTEREXAMPLES_FILE, cases, label=np.array(labels))


def deterministic(report: dict) -> dict:
    """The report without its timing: what must not depend on interruptions or devices."""
    return {k: v for k, v in report.items() if k != "timing"}


__all__ = ["StudyConfig", "run", "chunks_on_file", "process_chunk", "build_report", "deterministic", "prepare", "check_chunk"]
