# bodyx: two commands on a fresh machine.
#   make demo   set up .venv from pyproject.toml, generate the paper datasets (3 seeds),
#               run the ablation, write reports/demo/ and a rerun recording
#   make test   set up .venv and run the test suite
# and the committed reference report (10 paper seeds + 3 seeds of the static control):
#   make reference
VENV   ?= .venv
PY     := $(VENV)/bin/python
SEEDS  ?= 0 1 2
WORKERS ?= $(shell nproc)
DEMO_OUT ?= reports/demo
REFERENCE_SEEDS ?= 0 1 2 3 4 5 6 7 8 9
CONTROL_SEEDS ?= 0 1 2
REFERENCE_OUT ?= reports/paper

.PHONY: demo reference sweeps test test-integration test-slow test-fuzz test-readme setup sysdeps bench clean

setup: $(VENV)/.installed sysdeps

# System libraries: open3d needs libusb-1.0-0; PyBullet's EGL renderer needs Mesa's EGL.
sysdeps:
	@missing=""; for p in libusb-1.0-0 libegl1 libegl-mesa0 libgl1-mesa-dri; do \
	  dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing system packages:$$missing"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && $$SUDO apt-get install -y -qq $$missing >/dev/null; \
	fi

# pyproject.toml says what bodyx needs; constraints.txt pins the versions the committed
# reports were computed with, so they reproduce exactly.
$(VENV)/.installed: pyproject.toml constraints.txt
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c constraints.txt -e '.[test]'
	touch $@

demo: setup
	@n=$(words $(SEEDS)); i=0; for s in $(SEEDS); do i=$$((i + 1)); \
	  echo "demo: generating paper seed $$s, seed $$i of $$n"; \
	  $(VENV)/bin/bodyx-generate --preset paper --out datasets/paper-seed$$s --seed $$s --workers $(WORKERS) --resume || exit $$?; \
	done
	$(VENV)/bin/bodyx-generate --preset paper --out datasets/paper-mcap-sample --seed 0 --episodes 1 \
	  --format parquet,mcap --resume
	$(VENV)/bin/bodyx-eval ablate $(foreach s,$(SEEDS),datasets/paper-seed$(s)) --out $(DEMO_OUT)
	$(VENV)/bin/bodyx-eval view datasets/paper-seed0 --results $(DEMO_OUT) --episodes 0,1,2 --stride 5 --out $(DEMO_OUT)/paper-seed0.rrd
	@echo "report: $(DEMO_OUT)/ablation.md  claims: $(DEMO_OUT)/claims.md"
	@echo "open the recording: $(VENV)/bin/rerun $(DEMO_OUT)/paper-seed0.rrd"
	@echo "an MCAP episode (Foxglove, or rerun): datasets/paper-mcap-sample/mcap/episode-000000.mcap"

# Resumable: finished datasets are kept (--resume) and finished cell tables are cached.
reference: setup
	@n=$(words $(REFERENCE_SEEDS)); i=0; for s in $(REFERENCE_SEEDS); do i=$$((i + 1)); \
	  echo "reference: generating paper seed $$s, seed $$i of $$n"; \
	  $(VENV)/bin/bodyx-generate --preset paper --out datasets/paper-seed$$s --seed $$s --workers $(WORKERS) --resume || exit $$?; \
	done
	@n=$(words $(CONTROL_SEEDS)); i=0; for s in $(CONTROL_SEEDS); do i=$$((i + 1)); \
	  echo "reference: generating static seed $$s, seed $$i of $$n"; \
	  $(VENV)/bin/bodyx-generate --preset static --out datasets/static-seed$$s --seed $$s --workers $(WORKERS) --resume || exit $$?; \
	done
	$(VENV)/bin/bodyx-eval ablate $(foreach s,$(REFERENCE_SEEDS),datasets/paper-seed$(s)) \
	  $(foreach s,$(CONTROL_SEEDS),datasets/static-seed$(s)) --out $(REFERENCE_OUT)
	@echo "report: $(REFERENCE_OUT)/ablation.md  claims: $(REFERENCE_OUT)/claims.md"

# The regime reports (README, "Where each claim holds"); resumable, datasets shared through
# the content-addressed store datasets/store.
SWEEPS ?= resolution world-change sample-efficiency sample-efficiency-48 gaze-jitter coarse-block fine-element
sweeps: setup
	@for s in $(SWEEPS); do \
	  $(VENV)/bin/bodyx-sweep sweeps/$$s.toml --out reports/sweeps/$$s && \
	  $(PY) -m bodyx_sweep.variance_split sweeps/$$s.toml --out reports/sweeps/$$s --quiet || exit $$?; \
	done
	$(PY) -m bodyx_sweep.agreement reports/sweeps/resolution

# Three tiers (a test's pytest marks, listed in pyproject.toml, say which), each with a per-test timeout
# (pytest-timeout), so a hang fails its test instead of eating the CI budget. The fast and
# integration tiers run on every core (pytest-xdist), a test file to a worker, so a file's
# module fixtures are built once; the session's tiny dataset is shared by the workers.
TEST_WORKERS ?= $(shell nproc)
XDIST  := -n $(TEST_WORKERS) --dist loadfile
# test: the fast tier, real renders, stereo and fits on tiny data, in-process where the
# test is not about the process boundary.
test: setup
	$(PY) -m pytest -q $(XDIST) -m "not slow and not integration and not readme" --timeout=120

# test-integration: the subprocess, kill, cluster, plugin-install and full-disk tests, and
# whole commands against committed reports.
test-integration: setup
	$(PY) -m pytest -q $(XDIST) -m "integration and not slow and not readme" --timeout=600

test-slow: setup
	$(PY) -m pytest -q -m "slow and not readme" --timeout=1800

# Every command line of the README on tiny data (tests/test_readme_commands.py): long, since
# every README ablation scores all 47 attribute subsets with every classifier.
test-readme: setup
	$(PY) -m pytest -q -m readme --timeout=3600

# The hypothesis fuzz of every input kind (argv, config, spec, manifest, resume record) with
# more examples than the fast suite draws (BODYX_FUZZ_EXAMPLES there: 25 by default).
FUZZ_EXAMPLES ?= 100
test-fuzz: setup
	BODYX_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) $(PY) -m pytest -q -m "not slow" -k fuzz --timeout=600

bench: setup
	$(PY) benchmarks/generate_overhead.py
	$(PY) benchmarks/eval_throughput.py
	$(PY) benchmarks/mixture_restarts.py
	$(PY) benchmarks/sweep_overhead.py
	$(PY) benchmarks/sweep_plan.py
	$(PY) benchmarks/dense_throughput.py
	$(PY) benchmarks/kill_resume.py
	$(PY) benchmarks/startup.py

clean:
	rm -rf $(VENV) build *.egg-info
