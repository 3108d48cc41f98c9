"""Certified counts of the roots of f', f'' and f''' per interval where g > 0.

For one ray and one quadratic sub-segment the kernel minimises f = h - sqrt(g) (front
surface) and f_b = -h - sqrt(g) (minus the exit distance); write f_s = s h - sqrt(g) with
branch sign s = +1 or -1, and S = sqrt(g) > 0 on an interval where g > 0. Since h is
quadratic, h''' = 0, and multiplying each derivative by a positive factor gives

    2 S f'     = A1 S - B1,   A1 = 2 s h',      B1 = g'
    4 g S f''  = A2 S - B2,   A2 = 4 s h'' g,   B2 = 2 g g'' - g'^2
    8 g^2 S f''' = A3 S - B3, A3 = 8 s h''' g^2 (= 0), B3 = 4 g^2 g''' - 6 g g' g'' + 3 g'^3

so sign f^(k) = sign(A_k S - B_k). Now A S = B with S > 0 holds exactly when A^2 g = B^2
and A B >= 0 (if A = 0 then B = 0). Hence the roots of f_s^(k) in a g > 0 interval are the
roots there of the polynomial

    P_k = A_k^2 g - B_k^2        (degree 6, 12, 9: P1 = 4 h'^2 g - g'^2, as in the paper)

that satisfy the sign condition s * A_k B_k >= 0 (with A_k taken for s = +1). P_k does not
depend on s: its roots in g > 0 are those of the front and the back branch together.

Everything is exact: the float64 coefficients of h and g (computed by the kernel's own
`ray_space` and `g_coefficients`, so the study studies the kernel's polynomials) are
dyadic rationals and are converted without rounding. Roots are isolated in two ways:

- fast: float64 roots (`numpy.roots`) propose isolating intervals, and exact arithmetic
  certifies them: a sign change and exactly one Descartes sign variation (Bernstein-type
  test on the interval) for each, no variation on each gap between them;
- exact fallback, used for the whole case whenever a certificate fails: Sturm sequences
  of the square-free parts and bisection.

A sign at a root is decided by refining its interval until the polynomial in question
certainly has no root in it (Descartes / Sturm), or, if that does not happen, by an exact
gcd (it is then exactly zero). Floating point only proposes; it never decides a count.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from ._exact import Backend, backend as get_backend

#: Labels of the counted functions: (branch, order). Branch "front" is f = h - sqrt(g),
#: "back" is f_b = -h - sqrt(g); f''' is the same for both and listed once.
FUNCTIONS = (("front", 1), ("front", 2), ("front", 3), ("back", 1), ("back", 2))

#: Count reported for a function that vanishes identically on an interval.
IDENTICALLY_ZERO = -1

#: Bracket halvings before a shared root of two polynomials is tested by an exact gcd.
#: Any value is correct (the gcd decides); it only trades gcds against refinements.
_SEPARATE = 60


def _sgn(x) -> int:
    return (x > 0) - (x < 0)


class _Isolator:
    """Sturm sequence of the square-free part of a nonzero polynomial."""

    def __init__(self, p):
        if p.is_zero():
            raise ValueError("cannot isolate the roots of the zero polynomial")
        # Euclid on (p, p'): its last element is gcd(p, p'); dividing it out of p gives the
        # square-free part, whose own chain is then built (rare: only for multiple roots).
        chain = [p, p.derivative()]
        while not chain[-1].is_zero():
            chain.append(-(chain[-2] % chain[-1]))
        chain.pop()
        if chain[-1].degree() > 0:
            sf = p // chain[-1]
            chain = [sf, sf.derivative()]
            while not chain[-1].is_zero():
                chain.append(-(chain[-2] % chain[-1]))
            chain.pop()
        self.p = chain[0]
        self.chain = chain

    def variations(self, x) -> int:
        v, last = 0, 0
        for q in self.chain:
            s = _sgn(q(x))
            if s:
                if last and s != last:
                    v += 1
                last = s
        return v

    def count(self, a, b) -> int:
        """Distinct roots in the half-open interval (a, b]."""
        return self.variations(a) - self.variations(b)

    def free_closed(self, a, b) -> bool:
        """No root in the closed interval [a, b]."""
        return self.p(a) != 0 and self.count(a, b) == 0

    def roots(self, a, b, half):
        """Distinct roots in the open interval (a, b), ascending, as sign brackets.

        Each root comes as `[lo, hi]` with lo < root < hi, p(lo) * p(hi) < 0 and no other
        root in [lo, hi]. `half` is the rational 1/2 of the backend.
        """
        found = []
        stack = [(a, b, self.count(a, b))]
        while stack:
            lo, hi, n = stack.pop()
            if n == 0:
                continue
            if n == 1 and self.p(hi) == 0:
                found.append(self._bracket_exact(hi, lo, half))
                continue
            if n == 1 and self.p(lo) != 0:
                found.append([lo, hi])
                continue
            mid = (lo + hi) * half
            n_left = self.count(lo, mid)
            stack.append((mid, hi, n - n_left))
            stack.append((lo, mid, n_left))
        if self.p(b) == 0:  # counted in (a, b], but not inside the open interval
            found = [r for r in found if not (r[0] < b < r[1])]
        return sorted(found, key=lambda r: r[0])

    def _bracket_exact(self, x, lower, half):
        """A sign bracket around the rational root x that excludes every other root."""
        delta = (x - lower) * half
        while True:
            lo, hi = x - delta, x + delta
            if self.p(lo) != 0 and self.p(hi) != 0 and self.count(lo, hi) == 1:
                return [lo, hi]
            delta = delta * half

    def refine(self, r, half) -> None:
        """Halve the sign bracket `r` in place (a rational root at the midpoint is kept inside)."""
        lo, hi = r
        mid = (lo + hi) * half
        v = self.p(mid)
        if v == 0:
            quarter = (hi - lo) * half * half
            r[0], r[1] = mid - quarter, mid + quarter
            while not (self.p(r[0]) != 0 and self.p(r[1]) != 0 and self.count(r[0], r[1]) == 1):
                quarter = quarter * half
                r[0], r[1] = mid - quarter, mid + quarter
        elif _sgn(v) == _sgn(self.p(lo)):
            r[0] = mid
        else:
            r[1] = mid


class _Fallback(Exception):
    """A float-seeded certificate failed: recount the case on the Sturm path."""


def _descartes(bk, p, lo, hi) -> int:
    """Sign variations bounding the roots of p in the open interval (lo, hi) (same parity)."""
    q = p(bk.poly([lo, hi - lo]))
    if q.is_zero():
        raise _Fallback
    rev = bk.poly(list(reversed(q.coeffs())))
    coeffs = rev(bk.poly([1, 1])).coeffs()
    v, last = 0, 0
    for c in coeffs:
        sgn = _sgn(c)
        if sgn:
            if last and sgn != last:
                v += 1
            last = sgn
    return v


class _FastIsolator:
    """Float64-proposed, exactly certified root brackets of p on (0, 1) (see module doc)."""

    #: Half-widths tried for the brackets around the float64 roots.
    DELTAS = (2.0**-32, 2.0**-20, 2.0**-12)
    #: Bisection depth for certifying a gap between brackets root-free.
    GAP_SPLITS = 6

    def __init__(self, bk, p):
        if p.is_zero():
            raise ValueError("cannot isolate the roots of the zero polynomial")
        self.bk, self.p = bk, p

    def free_closed(self, a, b) -> bool:
        """True only if p certainly has no root in [a, b] (False may mean: not sure)."""
        return self.p(a) != 0 and self.p(b) != 0 and _descartes(self.bk, self.p, a, b) == 0

    def roots(self, a, b, half):
        p = self.p
        if p.degree() <= 0:
            return []
        if p(a) == 0 or p(b) == 0:
            raise _Fallback
        coeffs = [float(c) for c in reversed(p.coeffs())]
        if not all(np.isfinite(coeffs)):
            raise _Fallback
        z = np.roots(coeffs)
        fa, fb = float(a), float(b)
        cand = np.sort(z.real[(np.abs(z.imag) <= 1e-7 * np.maximum(1.0, np.abs(z))) & (z.real > fa - 1e-3) & (z.real < fb + 1e-3)])
        for delta in self.DELTAS:
            out = self._certify(cand, delta, a, b)
            if out is not None:
                return out
        raise _Fallback

    def _certify(self, cand, delta, a, b):
        bk, p = self.bk, self.p
        brackets = []
        for x in cand:
            lo = max(bk.q(float(x) - delta), a)
            hi = min(bk.q(float(x) + delta), b)
            if not lo < hi:
                continue
            if brackets and lo <= brackets[-1][1]:
                return None  # too close to tell apart at this width
            brackets.append([lo, hi])
        roots = []
        edges = [a]
        for r in brackets:
            if p(r[0]) == 0 or p(r[1]) == 0:
                return None
            v = _descartes(bk, p, r[0], r[1])
            if v == 1 and _sgn(p(r[0])) != _sgn(p(r[1])):
                roots.append(r)
            elif v != 0:
                return None
            edges += [r[0], r[1]]
        edges.append(b)
        for lo, hi in zip(edges[0::2], edges[1::2]):
            if lo < hi and not self._no_roots(lo, hi, self.GAP_SPLITS):
                return None  # a root the float64 solver did not see, or not sure
        return roots

    def _no_roots(self, lo, hi, splits) -> bool:
        """Certify that p has no root in the open (lo, hi): Descartes, bisecting if unsure."""
        v = _descartes(self.bk, self.p, lo, hi)
        if v == 0:
            return True
        if splits == 0 or v % 2 == 1:  # odd: certainly a root (p(lo), p(hi) nonzero)
            return False
        mid = (lo + hi) * self.bk.q(1, 2)
        if self.p(mid) == 0:
            return False
        return self._no_roots(lo, mid, splits - 1) and self._no_roots(mid, hi, splits - 1)

    def refine(self, r, half) -> None:
        mid = (r[0] + r[1]) * half
        v = self.p(mid)
        if v == 0:
            raise _Fallback
        if _sgn(v) == _sgn(self.p(r[0])):
            r[0] = mid
        else:
            r[1] = mid



@dataclasses.dataclass
class IntervalCount:
    """Certified roots of f^(k) on one maximal open interval (t0, t1) of [0, 1] with g > 0.

    `open0` / `open1`: that end is a root of g (else it is t = 0 or t = 1 with g > 0).
    `roots[(branch, order)]`: ascending list of `(t, kind)`; `t` is the midpoint of the
    root's certified bracket, which is at most 2**-30 wide; `kind` is "rise" (f^(k) goes from - to +: for order 1 a local
    minimum of f), "fall" or "touch" (no sign change: a root of even multiplicity). A
    function that vanishes identically on the interval has the list `None`.
    """

    t0: float
    t1: float
    open0: bool
    open1: bool
    roots: dict

    def count(self, branch: str, order: int) -> int:
        r = self.roots[(branch, order)]
        return IDENTICALLY_ZERO if r is None else len(r)

    def kinds(self, branch: str, order: int):
        r = self.roots[(branch, order)]
        return None if r is None else [k for _, k in r]

    def as_dict(self) -> dict:
        out = {"t0": self.t0, "t1": self.t1, "open0": self.open0, "open1": self.open1}
        for branch, order in FUNCTIONS:
            out[f"{branch}{order}"] = self.count(branch, order)
            kinds = self.kinds(branch, order)
            out[f"{branch}{order}_kinds"] = kinds
        return out


@dataclasses.dataclass
class CaseCount:
    """All maximal g > 0 intervals of [0, 1] of one case, in order."""

    intervals: list

    def as_dict(self) -> dict:
        return {"intervals": [iv.as_dict() for iv in self.intervals]}


def _conditions(bk: Backend, h, g):
    """Per order k: (A_k for the front branch, B_k) as exact polynomials (see module doc)."""
    g1 = g.derivative()
    g2 = g1.derivative()
    g3 = g2.derivative()
    h1 = h.derivative()
    h2 = h1.derivative()
    two = bk.q(2)
    a1, b1 = two * h1, g1
    a2, b2 = bk.q(4) * h2 * g, two * g * g2 - g1 * g1
    # A3 = 8 g^2 h''' vanishes for the quadratic h of a sub-segment; kept for general h.
    a3 = bk.q(8) * g * g * h2.derivative()
    b3 = bk.q(4) * g * g * g3 - bk.q(6) * g * g1 * g2 + bk.q(3) * g1 * g1 * g1
    return {1: (a1, b1), 2: (a2, b2), 3: (a3, b3)}


def _sign_root_expr(a, b, gv) -> int:
    """Exact sign of a*sqrt(gv) - b for rationals a, b and gv > 0."""
    if a >= 0 and b <= 0:
        return 0 if (a == 0 and b == 0) else 1
    if a <= 0 and b >= 0:
        return -1
    d = _sgn(a * a * gv - b * b)
    return d if a > 0 else -d


class _Counter:
    """Certified counter for one pair (h, g) of exact polynomials."""

    def __init__(self, bk: Backend, h, g, fast: bool = True):
        if g.is_zero():
            raise ValueError("g vanishes identically (zero radius on the ray): no interval to count on")
        self.bk, self.h, self.g = bk, h, g
        self.zero, self.one, self.half = bk.q(0), bk.q(1), bk.q(1, 2)
        self._iso = (lambda p: _FastIsolator(bk, p)) if fast else _Isolator
        self.iso_g = None if g.degree() <= 0 else self._iso(g)
        self.groots = []
        self.width = bk.q(1, 2**30)
        self.cond = _conditions(bk, h, g)

    # --- intervals of g > 0 -------------------------------------------------------------
    def g_roots(self):
        if self.iso_g is None:
            return []
        return self.iso_g.roots(self.zero, self.one, self.half)

    def _point_between(self, left, right, rights_iso, lefts_iso):
        """A rational strictly between two separated roots (brackets refined as needed)."""
        while not left[1] < right[0]:
            rights_iso.refine(left, self.half)
            lefts_iso.refine(right, self.half)
        return (left[1] + right[0]) * self.half

    def _to_float(self, r) -> float:
        """A float inside the bracket r of a root of g (refined to float64 resolution)."""
        for _ in range(200):
            lo, hi = float(r[0]), float(r[1])
            if hi - lo <= 4e-17 * max(1.0, abs(lo)):
                break
            self.iso_g.refine(r, self.half)
        return float((r[0] + r[1]) * self.half)

    # --- signs at a root of an isolated polynomial ----------------------------------------
    def _sign_at(self, iso_p, r, s_poly, iso_s) -> int:
        """Sign of `s_poly` at the root of iso_p.p bracketed by r (r refined in place).

        `iso_s` isolates s_poly (None if it is constant). The bracket is refined until
        s_poly has no root in it; if that has not happened after `_SEPARATE` halvings, the
        two polynomials may share this root, and an exact gcd decides (sign 0 if so).
        """
        if s_poly.is_zero():
            return 0
        if iso_s is None:
            return _sgn(s_poly(r[0]))
        for k in range(2 * _SEPARATE + 1):
            if iso_s.free_closed(r[0], r[1]):
                return _sgn(s_poly(r[0]))
            if k == _SEPARATE:
                common = iso_p.p.gcd(s_poly)
                if common.degree() >= 1 and _Isolator(common).count(r[0], r[1]) > 0:
                    return 0
            iso_p.refine(r, self.half)
        raise RuntimeError("root separation did not terminate")  # pragma: no cover - impossible

    def _f_sign(self, order, branch_sign, t) -> int:
        """Exact sign of f_s^(order) at a rational t with g(t) > 0."""
        a, b = self.cond[order]
        return _sign_root_expr(branch_sign * a(t), b(t), self.g(t))

    # --- the count -------------------------------------------------------------------------
    def count(self) -> CaseCount:
        g = self.g
        groots = self.groots = self.g_roots()
        brk = [None] + groots + [None]  # None stands for the ends t = 0 and t = 1
        gaps = []
        for i in range(len(brk) - 1):
            lo_r, hi_r = brk[i], brk[i + 1]
            if lo_r is None and hi_r is None:
                mid = self.half
            elif lo_r is None:
                mid = hi_r[0] * self.half if hi_r[0] > 0 else self._left_of(hi_r)
            elif hi_r is None:
                mid = (lo_r[1] + self.one) * self.half if lo_r[1] < 1 else self._right_of(lo_r)
            else:
                mid = self._point_between(lo_r, hi_r, self.iso_g, self.iso_g)
            gaps.append(g(mid) > 0)

        intervals = {}
        for i, positive in enumerate(gaps):
            if not positive:
                continue
            t0 = 0.0 if brk[i] is None else self._to_float(brk[i])
            t1 = 1.0 if brk[i + 1] is None else self._to_float(brk[i + 1])
            open0 = brk[i] is not None or g(self.zero) == 0
            open1 = brk[i + 1] is not None or g(self.one) == 0
            intervals[i] = IntervalCount(t0, t1, open0, open1, {f: [] for f in FUNCTIONS})

        for order in (1, 2, 3):
            self._count_order(order, intervals)
        return CaseCount([intervals[i] for i in sorted(intervals)])

    def _left_of(self, r):
        while not r[0] > 0:
            self.iso_g.refine(r, self.half)
        return r[0] * self.half

    def _right_of(self, r):
        while not r[1] < 1:
            self.iso_g.refine(r, self.half)
        return (r[1] + self.one) * self.half

    def _gap_index(self, r) -> int:
        """Index of the gap of [0, 1] between g roots that holds the bracket r.

        r holds no root of g; the brackets of g's roots are refined until they are
        disjoint from r, then those to its left are counted.
        """
        left = 0
        for gr in self.groots:
            while not (gr[1] < r[0] or gr[0] > r[1]):
                self.iso_g.refine(gr, self.half)
            left += gr[1] < r[0]
        return left

    def _count_order(self, order, intervals):
        g = self.g
        a, b = self.cond[order]
        p = b if a.is_zero() else a * a * g - b * b  # A = 0: P = -B^2 has the roots of B
        c = a * b  # sign condition for the front branch (the back branch has -c)
        branches = ("front",) if order == 3 else ("front", "back")
        if p.is_zero():
            self._identically(order, a, b, intervals, branches)
            return
        if p.degree() <= 0:
            return
        iso = self._iso(p)
        iso_c = None
        for r in iso.roots(self.zero, self.one, self.half):
            if self._sign_at(iso, r, g, self.iso_g) <= 0:
                continue  # g <= 0 there: no real square root, or an end of an interval
            gap = self._gap_index(r)
            if gap not in intervals:
                continue
            if iso_c is None and c.degree() > 0:
                iso_c = self._iso(c)
            sc = self._sign_at(iso, r, c, iso_c)
            while r[1] - r[0] > self.width:  # report t to about 1e-9 (counts need no more)
                iso.refine(r, self.half)
            for branch in branches:
                bs = 1 if branch == "front" else -1
                if bs * sc < 0:
                    continue  # a root of the other branch
                left = self._f_sign(order, bs, r[0])
                right = self._f_sign(order, bs, r[1])
                kind = "rise" if (left < 0 < right) else "fall" if (left > 0 > right) else "touch"
                t = float((r[0] + r[1]) * self.half)
                intervals[gap].roots[(branch, order)].append((t, kind))
        if order == 3:
            for iv in intervals.values():
                iv.roots[("back", 3)] = iv.roots[("front", 3)]

    def _identically(self, order, a, b, intervals, branches):
        """P_k == 0: per branch, f^(k) is identically zero or equals -2 B / (positive)."""
        for i, iv in intervals.items():
            for branch in branches:
                bs = 1 if branch == "front" else -1
                # f_s^(k) ~ bs A S - B and A^2 g = B^2, so bs A S = B or = -B on the whole
                # interval (analytic); the sign of bs A B where nonzero tells which.
                prod = (bs * a) * b
                if prod.is_zero() or self._positive_somewhere(prod, iv):
                    iv.roots[(branch, order)] = None
                else:
                    iv.roots[(branch, order)] = self._roots_of_b(b, iv)
            if order == 3:
                iv.roots[("back", 3)] = iv.roots[("front", 3)]

    def _positive_somewhere(self, prod, iv) -> bool:
        # prod has constant sign on the interval except at isolated roots; sample densely.
        q = self.bk.q
        t0, t1 = q(iv.t0), q(iv.t1)
        for k in range(1, 16):
            v = prod(t0 + (t1 - t0) * q(k, 16))
            if v != 0:
                return v > 0
        return True

    def _roots_of_b(self, b, iv):
        if b.degree() <= 0:
            return []
        iso = _Isolator(b)
        q = self.bk.q
        out = []
        for r in iso.roots(q(iv.t0), q(iv.t1), self.half):
            t = float((r[0] + r[1]) * self.half)
            left, right = _sgn(-b(r[0])), _sgn(-b(r[1]))
            out.append((t, "rise" if left < 0 < right else "fall" if left > 0 > right else "touch"))
        return out


def exact_polys(h, g, exact: Backend | str | None = None):
    """Float coefficient arrays (ascending) -> exact polynomials of the chosen backend."""
    bk = exact if isinstance(exact, Backend) else get_backend(exact)
    h = np.asarray(h, dtype=np.float64)
    g = np.asarray(g, dtype=np.float64)
    if h.shape != (3,) or g.shape != (5,):
        raise ValueError(f"h must have 3 and g 5 coefficients, got shapes {h.shape} and {g.shape}")
    if not (np.isfinite(h).all() and np.isfinite(g).all()):
        raise ValueError(f"coefficients must be finite, got h={h}, g={g}")
    return bk, bk.poly([bk.q(x) for x in h]), bk.poly([bk.q(x) for x in g])


def count_polys(h, g, exact: Backend | str | None = None, method: str = "auto") -> CaseCount:
    """Certified counts for the polynomials h (3 coefficients) and g (5), ascending, float64.

    `method`: "auto" (float64-proposed brackets, certified exactly; Sturm where a
    certificate fails), "sturm" (Sturm sequences only) or "fast" (no fallback: raises
    `RuntimeError` where a certificate fails; for tests).
    """
    bk, hp, gp = exact_polys(h, g, exact)
    return count_general(hp, gp, bk, method)


def count_general(h_poly, g_poly, exact: Backend | str | None = None, method: str = "auto") -> CaseCount:
    """Certified counts for exact polynomials h, g of any degree (planted tests use this)."""
    bk = exact if isinstance(exact, Backend) else get_backend(exact)
    if method not in ("auto", "sturm", "fast"):
        raise ValueError(f"unknown method {method!r}; use 'auto', 'sturm' or 'fast'")
    if method != "sturm":
        try:
            return _Counter(bk, h_poly, g_poly, fast=True).count()
        except _Fallback:
            if method == "fast":
                raise RuntimeError("a float64-proposed certificate failed") from None
    return _Counter(bk, h_poly, g_poly, fast=False).count()


@functools.cache
def _hg_fn():
    import jax

    from .._intersect import g_coefficients, ray_space

    def one(origin, direction, control, control_radius):
        q, r, _, _, _ = ray_space(origin, direction, control, control_radius)
        return g_coefficients(q, r)

    return jax.jit(jax.vmap(one))


def require_x64() -> None:
    """The study computes h and g in float64; refuse to run silently in float32."""
    import jax

    if not jax.config.jax_enable_x64:
        raise RuntimeError("the root study needs float64: call jax.config.update('jax_enable_x64', True) first")


def hg(origin, direction, control, control_radius):
    """h (M,3) and g (M,5), float64, exactly as the kernel builds them (`ray_space`, `g_coefficients`)."""
    require_x64()
    o = np.asarray(origin, np.float64).reshape(-1, 3)
    d = np.asarray(direction, np.float64).reshape(-1, 3)
    c = np.asarray(control, np.float64).reshape(-1, 3, 3)
    r = np.asarray(control_radius, np.float64).reshape(-1, 3)
    h, g = _hg_fn()(o, d, c, r)
    return np.asarray(h), np.asarray(g)


def count_cases(origin, direction, control, control_radius, exact: Backend | str | None = None) -> list:
    """Certified counts for M (ray, sub-segment) cases: a list of `CaseCount`."""
    from ._cases import check_cases

    o, d, c, r = check_cases(origin, direction, control, control_radius, tube=False)
    h, g = hg(o, d, c, r)
    bk = exact if isinstance(exact, Backend) else get_backend(exact)
    return [count_polys(h[i], g[i], bk) for i in range(len(h))]
