"""The eager compile and its partner process on a cold cache (`ckcm_ros.model.compiling`).

A cold import in a fresh interpreter starts one partner, which compiles functions into the
shared cache; the importing process then loads them. A warm import starts no partner. Both give
the same numbers, and every function is compiled or loaded exactly once in the importing process.
"""

import importlib
import json
import os
import pkgutil
import subprocess
import sys

import numba
import pytest

import ckcm_ros.model
from ckcm_ros.model import compiling

#: a fresh interpreter: import the model's compiled modules, report the partner and each
#: function's cache hits and misses. With WAIT_FOR set, it imports teleop (the last module) only
#: once the partner has claimed teleop's function: that function must then come from the cache.
_SCRIPT = """
import importlib, json, os, sys, threading, time
import numba
from ckcm_ros.model import compiling
*first, last = compiling.MODULES
modules = [importlib.import_module(m) for m in first]
partner = compiling._partner
if partner is not None:
    claim = os.path.join(partner.dir.name, os.environ["WAIT_FOR"])
    deadline = time.monotonic() + 600
    while not os.path.exists(claim) and partner.running() and time.monotonic() < deadline:
        time.sleep(0.01)
modules.append(importlib.import_module(last))
rc = None
if partner is not None:
    rc = partner.process.wait(timeout=600)
    for t in threading.enumerate():
        if t.name == "ckcm-compile-partner":
            t.join(timeout=60)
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
left = partner is not None and os.path.exists(partner.dir.name)
print(json.dumps(dict(partner=partner is not None, rc=rc, dir_left=left, units=units,
                      numbers=numbers)))
"""
_LAST = "ckcm_ros.model.teleop._line_fit"


def _import(cache, **env) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), WAIT_FOR=_LAST, **env)
    env.pop(compiling.CLAIMS_ENV, None)
    out = subprocess.run(
        [sys.executable, "-c", _SCRIPT], env=env, capture_output=True, text=True, timeout=900
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.splitlines()[-1])


@pytest.mark.process
@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="the partner needs two cores")
def test_a_cold_import_shares_the_compile_and_a_warm_one_loads_it_all(tmp_path):
    cold = _import(tmp_path)
    assert cold["partner"] and cold["rc"] == 0
    assert not cold["dir_left"], "the claims directory outlived the partner"
    units = cold["units"]
    assert {name.rsplit(".", 1)[0] for name in units} == set(compiling.MODULES)
    for name, (signatures, hits, misses) in units.items():
        assert hits + misses == signatures, f"{name} was loaded or compiled more than once"
    assert units[_LAST][1] == 1, "teleop's function was claimed by the partner, not loaded from it"
    assert sum(misses for _, _, misses in units.values()) >= 1  # and this process compiled too
    assert any(tmp_path.rglob("*.nbi"))  # NUMBA_CACHE_DIR is honoured

    warm = _import(tmp_path)
    assert not warm["partner"], "a warm cache started a partner"
    assert all(misses == 0 for _, _, misses in warm["units"].values())
    assert warm["numbers"] == cold["numbers"]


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


def test_claims_are_exclusive_and_a_missing_directory_is_said(tmp_path):
    assert compiling.claim(str(tmp_path), "f") is True
    assert compiling.claim(str(tmp_path), "f") is False
    assert compiling.claim(str(tmp_path / "gone"), "f") is None


@pytest.mark.process
def test_waiting_ends_when_the_function_is_done_or_the_other_process_is_gone(tmp_path):
    compiling.claim(str(tmp_path), "f.done")
    compiling.wait_done(str(tmp_path), "f", lambda: True)  # done: returns at once
    other = subprocess.Popen([sys.executable, "-c", "pass"])
    compiling.wait_done(str(tmp_path), "g", lambda: other.poll() is None)  # never done
    assert other.returncode == 0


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
def test_a_partner_that_imported_another_copy_of_the_package_claims_nothing(tmp_path):
    out = subprocess.run(
        [sys.executable, "-P", "-c", compiling._SERVE, str(tmp_path / "compiling.py")],
        env=dict(os.environ, **{compiling.CLAIMS_ENV: str(tmp_path)}),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 1 and "not " + str(tmp_path) in out.stderr
    assert list(tmp_path.iterdir()) == []
