"""Exact rational polynomials for the certified counter: python-flint or pure Python.

`backend(name)` returns a `Backend` whose `poly(coeffs)` builds a polynomial with
ascending rational coefficients and whose `q(x)` converts a float or an integer pair
exactly. `"flint"` uses `flint.fmpq_poly` (C, fast); `"fractions"` is a small pure-Python
stand-in with the same operations, used where python-flint is not installed (and in tests,
to check one against the other). Both are exact: no rounding anywhere.

The operations the counter needs, on either backend: `+ - *`, unary `-`, `divmod`,
`.gcd` (monic), `.derivative()`, `.degree()` (-1 for zero), `.is_zero()`, evaluation at a
rational `p(x)`, composition `p(q)` with a polynomial q, `.coeffs()` (ascending).
"""

from __future__ import annotations

from fractions import Fraction

try:  # python-flint is optional: the pure-Python backend below is the fallback.
    import flint as _flint
except ImportError:  # pragma: no cover - exercised only where flint is missing
    _flint = None


class FracPoly:
    """Polynomial with ascending `Fraction` coefficients (trailing zeros stripped)."""

    __slots__ = ("c",)

    def __init__(self, coeffs=()):
        c = [Fraction(x) for x in coeffs]
        while c and c[-1] == 0:
            c.pop()
        self.c = c

    def coeffs(self):
        return list(self.c)

    def degree(self) -> int:
        return len(self.c) - 1

    def is_zero(self) -> bool:
        return not self.c

    def __call__(self, x):
        """Value at a rational x, or the composition p(x(t)) for a polynomial x."""
        acc = FracPoly() if isinstance(x, FracPoly) else Fraction(0)
        for a in reversed(self.c):
            acc = acc * x + a
        return acc

    def __neg__(self):
        return FracPoly([-a for a in self.c])

    def __add__(self, other):
        other = _as_frac_poly(other)
        n = max(len(self.c), len(other.c))
        a = self.c + [Fraction(0)] * (n - len(self.c))
        b = other.c + [Fraction(0)] * (n - len(other.c))
        return FracPoly([x + y for x, y in zip(a, b)])

    __radd__ = __add__

    def __sub__(self, other):
        return self + (-_as_frac_poly(other))

    def __rsub__(self, other):
        return _as_frac_poly(other) - self

    def __mul__(self, other):
        other = _as_frac_poly(other)
        if not self.c or not other.c:
            return FracPoly()
        out = [Fraction(0)] * (len(self.c) + len(other.c) - 1)
        for i, a in enumerate(self.c):
            if a:
                for j, b in enumerate(other.c):
                    out[i + j] += a * b
        return FracPoly(out)

    __rmul__ = __mul__

    def __divmod__(self, other):
        other = _as_frac_poly(other)
        if other.is_zero():
            raise ZeroDivisionError("polynomial division by zero")
        rem = list(self.c)
        dq = len(rem) - len(other.c)
        if dq < 0:
            return FracPoly(), FracPoly(rem)
        quo = [Fraction(0)] * (dq + 1)
        lead = other.c[-1]
        for k in range(dq, -1, -1):
            coef = rem[k + len(other.c) - 1] / lead
            quo[k] = coef
            if coef:
                for j, b in enumerate(other.c):
                    rem[k + j] -= coef * b
        return FracPoly(quo), FracPoly(rem[: len(other.c) - 1])

    def __mod__(self, other):
        return divmod(self, other)[1]

    def __floordiv__(self, other):
        return divmod(self, other)[0]

    def derivative(self):
        return FracPoly([k * a for k, a in enumerate(self.c)][1:])

    def gcd(self, other):
        a, b = self, _as_frac_poly(other)
        while not b.is_zero():
            a, b = b, a % b
        if a.is_zero():
            return a
        lead = a.c[-1]
        return FracPoly([x / lead for x in a.c])

    def __repr__(self):
        return f"FracPoly({[str(x) for x in self.c]})"


def _as_frac_poly(x) -> FracPoly:
    return x if isinstance(x, FracPoly) else FracPoly([x])


class Backend:
    """Exact arithmetic: `poly(coeffs)`, `q(x)` (float or int -> exact rational), `name`."""

    def __init__(self, name: str):
        if name == "flint":
            if _flint is None:
                raise ValueError("backend 'flint' needs python-flint (pip install python-flint)")
            self.poly = _flint.fmpq_poly
            self._rational = _flint.fmpq
        elif name == "fractions":
            self.poly = FracPoly
            self._rational = Fraction
        else:
            raise ValueError(f"unknown exact backend {name!r}; use 'flint' or 'fractions'")
        self.name = name

    def q(self, x, den=None):
        """Exact rational: a float (every float64 is a dyadic rational) or num/den."""
        if den is not None:
            return self._rational(int(x), int(den))
        if isinstance(x, (int,)) and not isinstance(x, bool):
            return self._rational(x, 1)
        num, d = float(x).as_integer_ratio()  # raises on inf / nan
        return self._rational(num, d)


def backend(name: str | None = None) -> Backend:
    """The requested backend, or flint where installed and pure Python otherwise."""
    if name is None:
        name = "flint" if _flint is not None else "fractions"
    return Backend(name)
