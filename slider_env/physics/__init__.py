"""Numba kernels of the slider chain: arrays in, arrays out, no Python objects.

Modules, one concern each: ``layout`` (array slots and status codes), ``forces`` (forces and
energies), ``driving`` (critical dilations, half-cycles, runs), ``verlet`` (the paper's Verlet
rearrangement and its plain baseline), ``exact`` (closed-form event-driven rearrangement),
``modes`` (cluster eigen-decompositions), ``quasistatic`` (the mu_s = mu_d limit);
``compile_notice`` (one line on stderr when the kernels compile instead of loading from numba's
cache, installed here).
"""

from .compile_notice import install as _install_compile_notice

_install_compile_notice()
