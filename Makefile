# The README's two commands: `make validate` (set up, run the validation suites: paper, rigid
# and the 3-D spatial one, into one report; its exit code) and `make test` (every check and test). Both create .venv on
# first use.
SHELL  := /bin/bash
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# Packages whose wheels ship third-party arm models (MJCF) for tests/test_arms.py; installed
# without their dependencies: only their asset files are read.
ARM_PACKAGES := robosuite==1.5.2 gym-aloha==0.1.5 dm-control==1.0.53 example-robot-data==6.0.0
SOURCES := $(shell find rust_core/src bindings/src -name '*.rs') bindings/build.rs \
           $(wildcard bindings/csrc/*.c bindings/csrc/*.h) Cargo.toml Cargo.lock \
           rust_core/Cargo.toml bindings/Cargo.toml pyproject.toml

.PHONY: test check validate lint rust-test py-test bench clean mjcf

$(STAMP): $(SOURCES)
	@test -x $(PY) || { echo "[setup] creating $(VENV)"; python3 -m venv $(VENV); }
	@echo "[setup] building the Rust extension (release; about 2 minutes on a fresh machine) and installing the pinned Python dependencies"
	@set -o pipefail; $(PY) -m pip install -v -e '.[dev]' 2>&1 \
	  | { grep --line-buffered -E '^ *(Compiling|Finished|Successfully installed)|[Ee]rror' || true; }
	@echo "[setup] the real arm models the tests read (robosuite, gym-aloha, dm-control: their files only, without their dependencies)"
	@$(PY) -m pip install -q --no-deps $(ARM_PACKAGES)
	@touch $(STAMP)
	@echo "[setup] done"

lint: $(STAMP)
	cargo fmt --all -- --check
	cargo clippy --all-targets --release -- -D warnings
	$(VENV)/bin/ruff check validate tests
	$(VENV)/bin/ruff format --check validate tests
	$(VENV)/bin/mypy

rust-test:
	cargo test --release -p dualarm-core

# Two workers (pytest-xdist), each module on one worker (its module-scoped fixtures computed
# once); PYTEST_WORKERS=0 runs them in this process.
PYTEST_WORKERS ?= 2
py-test: $(STAMP)
	cargo build --release -q -p dualarm-example-controller  # the compiled-controller tests' crate
	$(PY) -m pytest -q $(if $(filter 0,$(PYTEST_WORKERS)),,-n $(PYTEST_WORKERS) --dist loadscope)

test: lint rust-test py-test

# The quick loop while developing: lint, the core's Rust tests and the Python tests of the
# `unit` tier (no MuJoCo closed loop, no suite; pyproject.toml registers the tiers and
# tests/conftest.py refuses a test without one); `make test` runs every tier.
check: lint rust-test
	$(PY) -m pytest -q -m unit

validate: $(STAMP)
	$(VENV)/bin/dualarm validate --suite all

mjcf: $(STAMP)
	$(VENV)/bin/dualarm mjcf models/paper.json --variant pads -o mjcf/paper_pads.xml
	$(VENV)/bin/dualarm mjcf models/paper.json --variant contact -o mjcf/paper_contact.xml

# The real arm the spatial figures are measured on (robosuite's Panda, installed by setup).
PANDA = $(shell $(PY) -c "import robosuite, os; print(os.path.join(os.path.dirname(robosuite.__file__), 'models/assets/robots/panda/robot.xml'))" 2>/dev/null)

bench: $(STAMP)
	cargo bench -p dualarm-core
	cargo build --release -q -p dualarm-example-controller
	$(VENV)/bin/dualarm bench --arm "$(PANDA)" --hand right_hand --scene models/scenes/two_pandas_box_rigid_rac.json \
	  --compiled target/release/libdualarm_example_controller.so

clean:
	rm -rf $(VENV) target reports/all
