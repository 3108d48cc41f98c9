"""A workaround for XLA's CPU backend, shared by the kernel's root search and the traversal.

`fence(tree, live)`: `tree` unchanged, computed once. XLA on the CPU fuses an expensive
elementwise result into each of its consumers and computes it again in every one (the
packet box test six times in a traversal step: a cumulative sum, scatter indices, counts);
an optimisation barrier does not stop it, since the CPU pipeline removes barriers before
fusion. A conditional's operands are materialised, so the result goes through one whose
predicate, `live >= 0` on a traced integer that is never negative, cannot be folded away.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def fence(tree, live):
    """`tree` as it is, materialised once (module docstring); `live`: a traced integer
    >= 0 (a loop index or count; under `vmap`, one that is not batched)."""
    return jax.lax.cond(live >= 0, lambda t: t, lambda t: jax.tree_util.tree_map(jnp.zeros_like, t), tree)
