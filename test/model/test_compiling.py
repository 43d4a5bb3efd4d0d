"""The eager compile, its locks and its partner process on a cold cache (`compiling`).

Two fresh interpreters import the model's compiled modules at the same time on one cold cache:
between them each function compiles once, and the one that started a partner loads what the
partner compiled. A warm import then loads everything and starts no partner. All give the same
numbers.
"""

import fcntl
import importlib
import json
import os
import pkgutil
import subprocess
import sys
import threading

import numba
import pytest

import ckcm_ros.model
from ckcm_ros.model import compiling

#: a fresh interpreter: import the model's compiled modules, report the partner and each
#: function's cache hits and misses. A process with a partner imports teleop (the last module)
#: only once the partner has exited: the partner took teleop's function first, so it must then
#: come from the cache.
_SCRIPT = """
import importlib, json, os
import numba
from ckcm_ros.model import compiling
*first, last = compiling.MODULES
modules = [importlib.import_module(m) for m in first]
partner = compiling._partner
rc = partner.process.wait(timeout=600) if partner is not None else None
modules.append(importlib.import_module(last))
units = {}
for m in modules:
    for name, f in vars(m).items():
        if isinstance(f, numba.core.registry.CPUDispatcher) and f.__module__ == m.__name__:
            if f.signatures and not f.targetoptions.get("no_cpython_wrapper"):
                s = f.stats
                units[m.__name__ + "." + name] = [
                    len(f.signatures), sum(s.cache_hits.values()), sum(s.cache_misses.values())
                ]
from ckcm_ros.model import CkcmModel
model = CkcmModel(None, "point_mass", "body")
p = model.home_pose() + 0.01
numbers = [model.actuator_forces(p, p, p).total.tolist(),
           model.forward_kinematics(model.inverse_kinematics(p)).tolist()]
print(json.dumps(dict(partner=partner is not None, rc=rc, units=units, numbers=numbers)))
"""
_LAST = "ckcm_ros.model.teleop._line_fit"


def _start(cache) -> subprocess.Popen:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    env.pop(compiling.PARTNER_ENV, None)
    env.pop(compiling.JOBS_ENV, None)
    return subprocess.Popen(
        [sys.executable, "-c", _SCRIPT], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )


def _result(process: subprocess.Popen) -> dict:
    out, err = process.communicate(timeout=900)
    assert process.returncode == 0, err.decode()[-3000:]
    return json.loads(out.decode().splitlines()[-1])


@pytest.mark.process
@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="the partner needs two cores")
def test_cold_imports_share_the_compile_and_a_warm_one_loads_it_all(tmp_path):
    first, second = _start(tmp_path), _start(tmp_path)  # at the same time, one cache
    cold = [_result(first), _result(second)]
    with_partner = [r for r in cold if r["partner"]]
    assert len(with_partner) == 1, "one partner between the two (the other waited for a lock)"
    assert with_partner[0]["rc"] == 0
    assert with_partner[0]["units"][_LAST][1] == 1, "teleop's function did not come from the cache"
    units = cold[0]["units"]
    assert {name.rsplit(".", 1)[0] for name in units} == set(compiling.MODULES)
    for name, (signatures, hits, misses) in units.items():
        other = cold[1]["units"][name]
        assert hits + misses == signatures == other[1] + other[2], f"{name}: loaded twice"
        assert misses + other[2] <= 1, f"{name} compiled in both processes"
    assert sum(misses for r in cold for _, _, misses in r["units"].values()) >= 1
    assert any(tmp_path.rglob("*.nbi"))  # NUMBA_CACHE_DIR is honoured

    warm = _result(_start(tmp_path))
    assert not warm["partner"], "a warm cache started a partner"
    assert all(misses == 0 for _, _, misses in warm["units"].values())
    assert warm["numbers"] == cold[0]["numbers"] == cold[1]["numbers"]


def test_every_module_with_eager_functions_is_in_the_partners_list():
    """The partner compiles only what it imports: a module missing from MODULES compiles alone."""
    found = set()
    for info in pkgutil.iter_modules(ckcm_ros.model.__path__, "ckcm_ros.model."):
        module = importlib.import_module(info.name)
        for f in vars(module).values():
            if isinstance(f, numba.core.registry.CPUDispatcher) and f.signatures:
                if f.__module__ == info.name and not f.targetoptions.get("no_cpython_wrapper"):
                    found.add(info.name)
    assert found == set(compiling.MODULES)


def test_a_held_lock_is_refused_or_waited_for_and_released_on_close(tmp_path):
    path = str(tmp_path / "cache" / "f.ckcm-lock")
    held = compiling.lock(path, wait=False)
    assert held is not None  # the cache directory is made if missing
    assert compiling.lock(path, wait=False) is None  # another open file: refused at once
    os.close(held)
    again = compiling.lock(path, wait=True)
    assert again is not None
    other = os.open(path, os.O_RDWR)
    with pytest.raises(BlockingIOError):  # a real flock, which other processes see
        fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
    os.close(other)
    os.close(again)
    (tmp_path / "blocked").write_text("")  # a file where the directory should be
    assert compiling.lock(str(tmp_path / "blocked" / "f.lock"), wait=True) is None


@pytest.mark.parametrize(
    ("value", "jobs"), [("1", 1), ("2", 2), ("8", 2), ("x", None), ("0", None)]
)
def test_compile_jobs(monkeypatch, value, jobs):
    """At most the usable cores; anything but a whole number >= 1 is refused, not guessed."""
    monkeypatch.setenv(compiling.JOBS_ENV, value)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1})
    if jobs is None:
        with pytest.raises(ValueError, match=compiling.JOBS_ENV):
            compiling._jobs()
    else:
        assert compiling._jobs() == jobs


@pytest.mark.process
def test_a_partner_that_imported_another_copy_of_the_package_compiles_nothing(tmp_path):
    out = subprocess.run(
        [sys.executable, "-P", "-c", compiling._SERVE, str(tmp_path / "compiling.py")],
        env=dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path), **{compiling.PARTNER_ENV: "1"}),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 1 and "not " + str(tmp_path) in out.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_waiter_gets_the_lock_once_it_is_released_or_gives_up(tmp_path, monkeypatch):
    path = str(tmp_path / "f.ckcm-lock")
    held = compiling.lock(path, wait=False)
    release = threading.Timer(0.05, os.close, (held,))
    release.start()
    got = compiling.lock(path, wait=True)  # returns once the holder has closed it
    release.join()
    assert got is not None
    monkeypatch.setattr(compiling, "_WAIT_S", 0.05)
    assert compiling.lock(path, wait=True) is None  # held for longer than _WAIT_S
    os.close(got)
