"""Array namespaces a system's right-hand side is written against.

A system writes its equations once, component by component, using plain
arithmetic and the functions of an ``ops`` namespace.  :data:`TORCH` evaluates
them on batched tensors (each component of shape ``(...)``); :data:`CASADI`
builds a symbolic SX graph from the same code.
"""

from __future__ import annotations

from types import SimpleNamespace

import casadi as ca
import torch

TORCH = SimpleNamespace(
    name="torch", sin=torch.sin, cos=torch.cos, tanh=torch.tanh, exp=torch.exp, sqrt=torch.sqrt
)
CASADI = SimpleNamespace(
    name="casadi", sin=ca.sin, cos=ca.cos, tanh=ca.tanh, exp=ca.exp, sqrt=ca.sqrt
)


def solve_sym3(m, b):
    """Solve ``M y = b`` for a symmetric 3x3 ``M`` by Cramer's rule, component-wise.

    ``m`` is a nested 3x3 list of components, ``b`` a list of 3 components; works
    for any namespace since it uses arithmetic only.  Returns a list of 3 components.
    """
    (m11, m12, m13), (_, m22, m23), (_, _, m33) = m
    c11 = m22 * m33 - m23 * m23
    c12 = m13 * m23 - m12 * m33
    c13 = m12 * m23 - m13 * m22
    c22 = m11 * m33 - m13 * m13
    c23 = m12 * m13 - m11 * m23
    c33 = m11 * m22 - m12 * m12
    det = m11 * c11 + m12 * c12 + m13 * c13
    b1, b2, b3 = b
    return [
        (c11 * b1 + c12 * b2 + c13 * b3) / det,
        (c12 * b1 + c22 * b2 + c23 * b3) / det,
        (c13 * b1 + c23 * b2 + c33 * b3) / det,
    ]
