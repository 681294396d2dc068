# hasel_ssm_ros: `make run` runs the main job (the record -> train -> control workflow on the
# simulated joint, through the ROS 2 node graph), `make test` the test suite.
# Both first make sure .venv exists and matches requirements.txt (idempotent; a no-op
# when nothing changed).

PYTHON ?= python3
VENV   := .venv
VPY    := $(VENV)/bin/python
REQ_STAMP  := $(VENV)/.requirements.stamp
PKG_STAMP  := $(VENV)/.editable.stamp
IFACE_STAMP := $(VENV)/.interfaces.stamp

# The rosidl package msg_defs/ (hasel_ssm_interfaces) is built with CMake and installed into
# .venv (tools/build_interfaces.py); rebuilt when its sources or the wheels change.
IFACE_INPUTS := tools/build_interfaces.py msg_defs/package.xml msg_defs/CMakeLists.txt \
                $(wildcard msg_defs/msg/*.msg)

# The editable install copies data_files (package.xml, config/*.yaml, msg_defs/msg/*.msg)
# into .venv/share, so re-run it when any of them changes.
PKG_INPUTS := setup.py setup.cfg package.xml resource/hasel_ssm_ros \
              $(wildcard config/*.yaml) $(wildcard config/sros2/*.xml) \
              $(wildcard msg_defs/msg/*.msg) \
              $(wildcard launch/*.launch.py)

export MPLBACKEND := Agg
export PIP_DISABLE_PIP_VERSION_CHECK := 1
export PIP_NO_INPUT := 1

.PHONY: run test venv clean-venv

run: venv
	$(VPY) -m hasel_ssm_ros.bench.workflow --out results/workflow --rate-aware

test: venv
	$(VPY) -m pytest -q test/

venv: $(PKG_STAMP)

$(REQ_STAMP): requirements.txt
	@test -x $(VPY) || { echo "Creating $(VENV) with $$($(PYTHON) --version)"; $(PYTHON) -m venv $(VENV); }
	$(VPY) -m pip install --progress-bar off "$$(grep -E '^pip==' requirements.txt)"
	$(VPY) -m pip install --progress-bar off -r requirements.txt
	@touch $@

$(IFACE_STAMP): $(REQ_STAMP) $(IFACE_INPUTS)
	$(VPY) tools/build_interfaces.py
	@touch $@

$(PKG_STAMP): $(REQ_STAMP) $(IFACE_STAMP) $(PKG_INPUTS)
	$(VPY) -m pip install --progress-bar off --no-deps --no-build-isolation -e .
	@touch $@

clean-venv:
	rm -rf $(VENV)
