"""The one tolerance for floats compared across machines, and the helper that applies it.

A test compares *across machines* when one side was computed somewhere else: a stored
fixture (``tests/golden/metrics.json``, ``tests/recorder/data/*.mcap``), or numbers typed
into a test from another machine's run.  The runs are deterministic, but not bit for bit
across CPUs: numpy's kernels (and the libm under them) pick their code path by the CPU's
vector extensions, so a sum or a product may round differently in its last bit, and the
closed loop carries that bit on through every later step.  Both sides computed in one
test run, on this machine, still compare exactly (``==``).

Measured on an AMD EPYC against fixtures written on an Intel machine:

- ``tests/golden/metrics.json`` (13 scenarios, 43,954 floats): 24 differ, the largest by
  1.2e-15 relative (8 units in the last place, a robot's position late in the 3x3 mobile
  run); pollution values by at most 2.7e-16 (2 ulp).
- ``tests/recorder/data/lossy-2x2-62eb73b.mcap`` analysed against this version's run
  (``tests/recorder/test_legacy.py``): 42 floats differ, the largest by 3.5e-16 (2 ulp;
  ``overdose_final`` 2.480737748990836 against 2.4807377489908355 is 1 ulp).

:data:`CROSS_MACHINE_RTOL` is 1e-9: the differences are rounding only, and rounding's
worst case grows about linearly with the steps of a run (a 5 s run at dt = 0.002 is
2,500 steps: 2,500 × 1.1e-16 ≈ 3e-13), so 1e-9 stands more than three orders of
magnitude above that bound and six above what is measured, while a change of the model
or of a controller's decisions moves the numbers by 1e-6 or more.  It is the figure of
``conftest.ORACLE_REL`` for the same reason.  :data:`CROSS_MACHINE_ATOL` is the floor
for a value that is zero, or rounds to about zero, on one machine (P at t = 0, an
overdose of -0.0): far below any quantity the simulator reports that is not zero.

Integers, booleans, strings, bytes, None and keys compare exactly; NaN equals NaN.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from numbers import Integral, Real
from typing import Any

import numpy as np

CROSS_MACHINE_RTOL = 1e-9
"""Relative tolerance of a float computed on another machine (see the module's docstring)."""
CROSS_MACHINE_ATOL = 1e-12
"""Absolute floor of that tolerance, for values that are zero on one side."""


def _is_sequence(v: Any) -> bool:
    return isinstance(v, np.ndarray) or (isinstance(v, Sequence) and not isinstance(v, (str, bytes, bytearray)))


def _is_float(v: Any) -> bool:
    return isinstance(v, (float, np.floating))


def _is_int(v: Any) -> bool:
    return isinstance(v, Integral) and not isinstance(v, (bool, np.bool_))


def mismatches(actual: Any, expected: Any, path: str = "") -> list[str]:
    """Where ``actual`` differs from ``expected`` (computed on another machine), in order:
    ``path: actual != expected`` lines, the path in keys (``.key``) and indices (``[i]``).

    Mappings compare key by key (a missing or unexpected key is a difference); lists,
    tuples and arrays item by item (an array as its nested list); a float expected to
    :data:`CROSS_MACHINE_RTOL` (an int or a float actual); everything else exactly, of
    the same kind.
    """
    where = path or "(value)"
    if isinstance(expected, Mapping) and isinstance(actual, Mapping):
        out = [f"{path}.{k}: missing" for k in expected if k not in actual]
        out += [f"{path}.{k}: unexpected" for k in actual if k not in expected]
        for k in expected:
            if k in actual:
                out += mismatches(actual[k], expected[k], f"{path}.{k}")
        return out
    if _is_sequence(expected) and _is_sequence(actual):
        a = actual.tolist() if isinstance(actual, np.ndarray) else actual
        e = expected.tolist() if isinstance(expected, np.ndarray) else expected
        if len(a) != len(e):
            return [f"{where}: length {len(a)} != {len(e)}"]
        return [d for i, (x, y) in enumerate(zip(a, e)) for d in mismatches(x, y, f"{path}[{i}]")]
    if _is_float(expected) and isinstance(actual, Real) and not isinstance(actual, (bool, np.bool_)):
        x, y = float(actual), float(expected)
        if math.isnan(x) and math.isnan(y):
            return []
        if math.isclose(x, y, rel_tol=CROSS_MACHINE_RTOL, abs_tol=CROSS_MACHINE_ATOL):
            return []
        rel = abs(x - y) / max(abs(x), abs(y)) if math.isfinite(x - y) else math.inf
        return [f"{where}: {actual!r} != {expected!r} (relative {rel:.2g})"]
    if _is_int(expected) and _is_int(actual):
        return [] if int(actual) == int(expected) else [f"{where}: {actual!r} != {expected!r}"]
    bools = (bool, np.bool_)
    same_kind = type(actual) is type(expected) or (isinstance(actual, bools) and isinstance(expected, bools))
    return [] if same_kind and actual == expected else [f"{where}: {actual!r} != {expected!r}"]


def assert_close(actual: Any, expected: Any, what: str, show: int = 8) -> None:
    """Assert ``actual`` equals ``expected``, a value computed on another machine, to
    :data:`CROSS_MACHINE_RTOL` (scalars, sequences, arrays and nested dicts of them).

    The message names ``what``, how many values differ and the key path of the first
    (then up to ``show`` in all)."""
    diff = mismatches(actual, expected)
    if diff:
        raise AssertionError(f"{what}: {len(diff)} difference(s) beyond CROSS_MACHINE_RTOL = {CROSS_MACHINE_RTOL:g}, "
                             f"first at {'; '.join(diff[:show])}")
