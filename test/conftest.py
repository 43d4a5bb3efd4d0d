"""Test-wide settings: loopback ROS traffic, a ROS domain per test, and the kind markers.

Every test carries one of the markers ``unit``, ``ros`` or ``process`` (see docs/testing.md).
"""

import functools
import inspect
import itertools
import os
import re
import subprocess

import pytest

from ckcm_ros.tools.procs import confine_to_loopback

# Every participant of the tests (this process and its children) binds to 127.0.0.1 only.
confine_to_loopback(os.environ, force=True)
os.environ.setdefault("ROS_DOMAIN_ID", "57")

# Tests that start ROS processes take a fresh domain each, so a straggler from one test
# can never talk to the next. CKCM_TEST_DOMAIN_BASE lets parallel runs stay apart; the workers of
# one run (pytest-xdist: ``gw0``, ``gw1``...) take DOMAINS_PER_WORKER ids each from it. A worker
# that replaces a crashed one gets the next number, and so the ids of a live worker; a crash has
# failed the run already.
DOMAINS_PER_WORKER = 30
_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
_FIRST = int(os.environ.get("CKCM_TEST_DOMAIN_BASE", "100"))
if _FIRST + DOMAINS_PER_WORKER * _WORKERS > 233:  # ids above 232 do not work
    raise pytest.UsageError(
        f"{_WORKERS} test workers from CKCM_TEST_DOMAIN_BASE={_FIRST} need ROS domains up to "
        f"{_FIRST + DOMAINS_PER_WORKER * _WORKERS - 1}, and 232 is the last: lower the base or "
        "the number of workers"
    )
_WORKER = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw")) % _WORKERS
_BASE = _FIRST + DOMAINS_PER_WORKER * _WORKER
_domains = itertools.cycle(range(_BASE, _BASE + DOMAINS_PER_WORKER))


@pytest.fixture
def ros_domain() -> int:
    """A ROS domain id of this test's own."""
    return next(_domains)


@pytest.fixture(scope="module")
def module_ros_domain() -> int:
    """A ROS domain id of this module's own, for a module-wide fixture."""
    return next(_domains)


@pytest.fixture
def context(ros_domain):
    """An rclpy context of its own on this test's domain, shut down after the test."""
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    yield ctx
    ctx.try_shutdown()


@pytest.fixture
def ros_env(ros_domain) -> dict:
    """Environment for child processes: the loopback profile on this test's domain."""
    env = confine_to_loopback(dict(os.environ), force=True)
    env["ROS_DOMAIN_ID"] = str(ros_domain)
    env["PYTHONUNBUFFERED"] = "1"
    return env


# -- markers ----------------------------------------------------------------------------------
KINDS = ("unit", "ros", "process")
#: Fixtures that decide the kind: child processes get ``ros_env``, rclpy in-process a context.
PROCESS_FIXTURES = {"ros_env"}
ROS_FIXTURES = {"context", "ros_domain", "module_ros_domain"}
#: Words in the source of a test (or of its fixtures) that start a child process or use rclpy.
PROCESS_WORDS = re.compile(
    r"\b(subprocess|Popen|ProcessGroup|Arm|run_cli|start_arm|wait_for_line)\b"
)
ROS_WORDS = re.compile(
    r"\b(rclpy\.init|rclpy\.create_node|Context\(|Probe|SingleThreadedExecutor)\b"
)
_GUARD = "_unit_tests_stay_in_process"


def _source(obj) -> str:
    try:
        return inspect.getsource(obj)
    except (OSError, TypeError):
        return ""


def _is_ours(func) -> bool:
    """A fixture of this suite (pytest's own fixtures say nothing about the kind of a test)."""
    here = os.path.dirname(__file__)
    return os.path.dirname(os.path.abspath(inspect.getfile(func))).startswith(here)


def kind_of(item: pytest.Item) -> str:
    """``unit``, ``ros`` or ``process``: an explicit marker, else the fixtures, else the source.

    The source is the test function's and that of every fixture of this suite it uses, so a pure
    test in a file of process tests stays ``unit``. A test that reaches processes some other way
    needs an explicit marker; :func:`_unit_tests_stay_in_process` fails it until it has one.
    """
    explicit = [k for k in KINDS if item.get_closest_marker(k) is not None]
    if explicit:
        return explicit[0]
    fixtures = set(getattr(item, "fixturenames", ()))
    if fixtures & PROCESS_FIXTURES:
        return "process"
    source = _source(getattr(item, "function", None))
    defs = getattr(getattr(item, "_fixtureinfo", None), "name2fixturedefs", {})
    for name in fixtures - {_GUARD}:  # e.g. a module fixture that starts an Arm
        source += "".join(_source(d.func) for d in defs.get(name, ()) if _is_ours(d.func))
    if PROCESS_WORDS.search(source):
        return "process"
    if fixtures & ROS_FIXTURES or ROS_WORDS.search(source):
        return "ros"
    return "unit"


def pytest_collection_modifyitems(config, items):
    """Give every test without one its kind marker (the ament lint tests keep ``linter``)."""
    for item in items:
        if not any(item.get_closest_marker(k) for k in ("linter",) + KINDS):
            item.add_marker(getattr(pytest.mark, kind_of(item)))


@functools.cache
def _fonts_listed() -> None:
    """Load (or build) matplotlib's font list once per process, before a guard is set.

    On a machine without matplotlib's cache (a fresh CI machine) its first import lists the
    system's fonts with ``fc-list``: a child process of matplotlib's, not of the test.
    """
    import matplotlib.font_manager  # noqa: F401  (the import builds the list)


@pytest.fixture(autouse=True)
def _unit_tests_stay_in_process(request, monkeypatch):
    """A ``unit`` test that starts a process or an rclpy context fails: its marker is wrong."""
    if request.node.get_closest_marker("unit") is None:
        return
    _fonts_listed()

    def refuse(what):
        def guard(*args, **kwargs):
            raise AssertionError(f"a test marked unit {what}: mark it ros or process")

        return guard

    monkeypatch.setattr(subprocess.Popen, "__init__", refuse("started a child process"))
    import rclpy.context

    monkeypatch.setattr(rclpy.context.Context, "init", refuse("initialised an rclpy context"))
