"""The intersection kernel's stages, public for research: experiments, notebooks, figures, tests.

`tubejax.intersect` runs them in this order for one ray and one piece (a Bezier tube of 3 or
4 control points); each is a pure, jit-able, vmappable JAX function, and the pipeline takes
the root finder, the g solver and the minimum strategy as parameters (see
`tubejax._intersect`'s docstring for the derivation of the guarantee). GLSL twins are named
in brackets.

Pipeline (`tubejax/_intersect.py`, [glsl/intersect.glsl])
    `intersect`            the whole pipeline; `find_root=`, `g_solver=`, `extremes=`
    `Hit`                  its result (hit, distance, t, normal, color)
    `ray_frame`            unit ray direction and two unit vectors completing a frame [frame.glsl]
    `ray_space`            the piece in normalised ray space: q, r, frame, offset, scale
    `g_coefficients`       h(t) = x(t) and g(t) = r^2 - y^2 - z^2
    `p1_coefficients`      P1 = 4 h'^2 g - g'^2 = 4 g f' e': every stationary point of f, e
    `g_roots`              roots of g in [0, 1] (derivative cascade)
    `real_intervals`       the maximal intervals where g > 0, with open/closed ends
    `stationary_points`    candidates holding every extremum of f and e (roots of P1, P1', h')
    `chord`                entry f, exit e and g at t, from the curve's coordinates
    `chord_extremes`       the kernel's strategy: min f, max e per interval
    `union_hit`            first boundary beyond `near` of the union of [min f, max e]
    `hit_record`           distance, t, normal, colour from the hit's (x, t)

Strategies and root finders
    `chord_extremes`       the guaranteed strategy (default)
    `paper_extremes`       the paper's f''' -> f'' -> f' scheme under the same interface
    `paper_minimum`        the paper's scheme for one interval and one branch
    `f_derivative`         f^(k) = d^k/dt^k (hsign h - sqrt(g)), k <= 3 (the paper's functions)
    `g_floor`              the floor of g in `f_derivative`, per dtype
    `bisect`               bisection, the default `find_root` ([glsl/roots.glsl])
    `newton_root`, `itp_root`   the `newton` and `itp` methods' root finders
    `closed_form_g_roots`  the `quartic` method's g solver (Ferrari)

Culling (`tubejax/_trace.py`, what `trace` does before the kernel without a BVH)
    `bounding_spheres`     a conservative sphere around each piece's tube
    `may_hit`              (rays, pieces) mask: the ray's line meets the sphere beyond `near`

Polynomials (`tubejax/_poly.py`, `tubejax/_roots.py`, [glsl/poly.glsl, glsl/roots.glsl])
    `bezier_to_monomial`, `poly_eval`, `poly_derivative`, `poly_mul`,
    `quadratic_roots`, `poly_roots` (the derivative cascade, any degree >= 3)
"""

from __future__ import annotations

from ._intersect import Hit as Hit
from ._intersect import chord as chord
from ._intersect import chord_extremes as chord_extremes
from ._intersect import g_coefficients as g_coefficients
from ._intersect import g_roots as g_roots
from ._intersect import hit_record as hit_record
from ._intersect import intersect as intersect
from ._intersect import p1_coefficients as p1_coefficients
from ._intersect import ray_space as ray_space
from ._intersect import real_intervals as real_intervals
from ._intersect import stationary_points as stationary_points
from ._intersect import union_hit as union_hit
from ._frame import ray_frame as ray_frame
from ._trace import bounding_spheres as bounding_spheres, may_hit as may_hit
from ._paper_scheme import f_derivative as f_derivative
from ._paper_scheme import g_floor as g_floor
from ._paper_scheme import paper_extremes as paper_extremes
from ._paper_scheme import paper_minimum as paper_minimum
from ._poly import bezier_to_monomial as bezier_to_monomial
from ._poly import poly_derivative as poly_derivative
from ._poly import poly_eval as poly_eval
from ._poly import poly_mul as poly_mul
from ._roots import FindRoot as FindRoot
from ._roots import bisect as bisect
from ._roots import poly_roots as poly_roots
from ._roots import quadratic_roots as quadratic_roots
from .methods.itp import itp_root as itp_root
from .methods.newton import newton_root as newton_root
from .methods.quartic import closed_form_g_roots as closed_form_g_roots
