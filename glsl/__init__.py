"""GLSL sources of tubejax (shipped as package data; see glsl/README)."""
