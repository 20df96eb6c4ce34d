# fj_control: `make demo` and `make test` set up .venv/ from the pinned lock file first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
OUT ?= results

# DDS stays on this machine: loopback discovery only, a domain of our own.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= 77
export MPLBACKEND := Agg
export PYTHONDONTWRITEBYTECODE := 1

.PHONY: setup demo test bench results-doc clean

setup: $(STAMP)

# control_msgs is not on PyPI: interfaces/build_control_msgs.py builds the interfaces the
# package uses (interfaces/control_msgs) into the venv with rosidl from the wheels, or
# builds nothing where a ROS 2 installation provides control_msgs (docs/interfaces.md).
INTERFACES := $(wildcard interfaces/control_msgs/*.* interfaces/control_msgs/*/*)

$(STAMP): requirements.txt setup.py interfaces/build_control_msgs.py $(INTERFACES)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip==26.3
	$(BIN)/python -m pip install --quiet -r requirements.txt
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	$(BIN)/python interfaces/build_control_msgs.py
	touch $(STAMP)

# The main job: the sec. 4.1 step through the ROS nodes (lockstep), then the offline grid
# with the peer methods and figures, and the sec. 4.2 path on the coupled six-axis plant,
# offline (every method) and through the ROS nodes beside the offline run. Last, axis 1 of
# an example "true robot" identified through the plant node, and the sec. 4.1 step with
# designs from the identified, the true and the config parameters (docs/identification.md).
demo: $(STAMP)
	$(BIN)/fj-sim joint-step --out $(OUT)
	$(BIN)/fj-experiment joint-step --out $(OUT)
	$(BIN)/fj-experiment path --out $(OUT)/path
	$(BIN)/fj-sim path --out $(OUT)/path
	$(BIN)/fj-identify sim --true-params config/examples/true_robot.yaml --joint axis1 \
		--periods 4 --compare --out $(OUT)/identify
	@# do docs/results.md and the README still show these numbers? (reports, never fails the demo)
	-$(BIN)/python -m docs_tools.results --results $(OUT)

# Rewrite the generated tables of docs/results.md and README.md from the CSVs of make demo.
results-doc: $(STAMP)
	$(BIN)/python -m docs_tools.results --results $(OUT) --write

# The tests' gain servers cache their schedules under build/ (filled by the first one), not
# in the user's cache (docs/performance.md, "Gain server start-up").
test: $(STAMP)
	XDG_CACHE_HOME=$(CURDIR)/build/test-cache $(BIN)/python -m pytest -q test

bench: $(STAMP)
	$(BIN)/python -m bench.run_all

clean:
	rm -rf $(VENV) build install log results
