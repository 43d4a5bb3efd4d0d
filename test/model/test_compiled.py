"""Every compiled function of the model compiles at import, so no control step ever compiles.

A numba function without explicit signatures compiles at its first call (0.1-2 s with a cold
cache): in a node that is a control step. So each one that Python calls has its signatures and
refuses to compile more; the helpers that only compiled code calls have no Python entry at all.
The one exception are the kernels' twins that release the GIL: they compile at the first batch
that `kernels.apply` splits across threads, which no control step makes.
"""

import importlib

import numba
import numpy as np
import pytest

from ckcm_ros.model import compiling, kernels, wire

#: every module with compiled entry points (test_compiling checks that the list is complete)
MODULES = [importlib.import_module(name) for name in compiling.MODULES]


def _dispatchers():
    for module in MODULES:
        for name, obj in vars(module).items():
            own = getattr(obj, "__module__", None) == module.__name__
            if own and isinstance(obj, numba.core.registry.CPUDispatcher):
                yield f"{module.__name__}.{name}", obj


def test_every_python_entry_is_compiled_at_import():
    found = dict(_dispatchers())
    assert len(found) > 20  # the walk sees the kernels
    for name, f in found.items():
        if f.targetoptions.get("no_cpython_wrapper"):
            continue  # a helper: compiled code calls it, Python cannot
        assert f.signatures, f"{name} has no signature: it would compile at its first call"
        with pytest.raises(TypeError, match="No matching definition"):
            f(*([np.zeros(3, dtype=np.int64)] * len(f.signatures[0])))


def test_control_kernels_hold_the_gil_and_only_their_twins_release_it():
    """Control steps' kernels keep the GIL; only the split shares' twins release it."""
    every = (kernels.legs, kernels.forces, kernels.forward_dynamics, kernels.workspace)
    for kernel in (*every, kernels.measured_state, kernels.plant_step):
        assert not kernel.targetoptions.get("nogil"), kernel.py_func.__name__
        twin = kernels._releasing(kernel)
        assert twin is kernels._releasing(kernel)  # compiled once
        assert twin.targetoptions.get("nogil") and twin.signatures == kernel.signatures
        with pytest.raises(TypeError, match="No matching definition"):
            twin(*([np.zeros(3, dtype=np.int64)] * len(twin.signatures[0])))


def test_wire_kernels_take_read_only_and_strided_vectors():
    """Messages give read-only and strided views; they take the compiled signatures."""
    w = np.zeros((19, 2))
    w[6] = 1.0
    view = w[:, 0]
    view.flags.writeable = False
    phi, status = wire.pose_from_wire(view[:7], 1e-6)
    assert status == wire.OK and np.all(phi == 0.0)
    assert wire.state_from_wire(view, 1e-6)[3] == wire.OK
    pose = wire.state_to_wire(view[:6], view[6:12], view[12:18])[:7]
    np.testing.assert_array_equal(pose, [0, 0, 0, 0, 0, 0, 1])
