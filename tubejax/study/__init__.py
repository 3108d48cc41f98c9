"""Numerical study of f(t) = h(t) - sqrt(g(t)): the paper's root-count claims (Sect. 3.2)."""
