# Set-up is part of every target: a fresh clone needs only `make demo` or `make test`.
VENV ?= .venv
PYTHON := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup demo test

$(STAMP): pyproject.toml
	@# torchcodec (LeRobot's default video decoder) needs FFmpeg's shared libraries; without them
	@# lerobot_mate falls back to PyAV, so a failed install is not fatal.
	@command -v ffmpeg >/dev/null 2>&1 || { apt-get update -qq && apt-get install -y -qq ffmpeg; } \
		|| echo "FFmpeg could not be installed: videos will be decoded with PyAV."
	test -x $(PYTHON) || python3 -m venv $(VENV)
	$(PYTHON) -m pip install -q -e ".[test,plot]"
	touch $(STAMP)

setup: $(STAMP)

demo: setup
	$(PYTHON) scripts/demo.py

test: setup
	$(PYTHON) -m pytest
