# Two commands do everything on a fresh machine:  make demo  and  make test.
# Every process started from here keeps ROS traffic on loopback and on its own domain.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
OUT    ?= out

# config/fastdds_loopback.xml binds the DDS sockets to 127.0.0.1 (docs/networking.md); a robot network
# names its own profile here instead.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export FASTRTPS_DEFAULT_PROFILES_FILE ?= $(CURDIR)/config/fastdds_loopback.xml
export ROS_DOMAIN_ID ?= 57
export PYTHONDONTWRITEBYTECODE := 1

STAMP := $(VENV)/.ckcm-installed

.PHONY: venv demo lint test test-fast paper paper-docs bench clean

$(STAMP): requirements.txt requirements-dev.txt setup.py setup.cfg package.xml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -r requirements.txt -r requirements-dev.txt
	$(BIN)/pip install -q -e .
	# compile the numba kernels once into their cache (a node then starts in about a second)
	$(BIN)/python -c "import ckcm_ros.model.kernels, ckcm_ros.model.wire, ckcm_ros.model.payload_estimator, ckcm_ros.model.teleop"
	touch $@

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/ckcm_demo --out $(OUT)/demo

# The gate: style, types and the ament lint tests (their configuration: pyproject.toml, setup.cfg).
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/python -m pytest -q -m linter test

# Everything: the gate first, then every test but the lint tests it ran (docs/testing.md), in
# TEST_WORKERS processes (pytest-xdist; a test file stays in one of them; 0: in pytest's own);
# then the tests that judge wall-clock timing, one at a time.
TEST_WORKERS ?= 2
test: lint
	$(BIN)/python -m pytest -q -m "not linter and not timing" -n $(TEST_WORKERS) --dist loadfile test
	$(BIN)/python -m pytest -q -m timing test

# The pure model and conversion tests only (marker unit): under 30 s.
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m unit test

paper: $(STAMP)
	$(BIN)/ckcm_paper --out $(OUT)/paper

paper-docs: $(STAMP)
	$(BIN)/ckcm_paper --out docs

bench: $(STAMP)
	for b in bench/bench_*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf build install log $(OUT) .pytest_cache
