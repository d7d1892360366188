# Two set-up commands (README): `make demo` and `make test`. Both build .venv from scratch when
# needed: lmplace with its dev extra, every plugin under plugins/, and the system library open3d
# needs at import time (libusb-1.0-0, installed with apt-get when running as root).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
PLUGINS := $(wildcard plugins/*/pyproject.toml)
DEMO_OUT ?= demo-output

.PHONY: setup system-deps test demo bench lint clean

setup: system-deps $(VENV)/.installed

$(VENV)/.installed: pyproject.toml $(PLUGINS)
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]' $(foreach p,$(PLUGINS),-e $(dir $(p)))
	touch $@

system-deps:
	@if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing libusb-1.0-0 (needed by open3d)"; \
	    (apt-get install -y -q libusb-1.0-0 >/dev/null 2>&1 || \
	     (apt-get update -q >/dev/null && apt-get install -y -q libusb-1.0-0 >/dev/null)); \
	  else \
	    echo "open3d needs the system library libusb-1.0-0: run 'sudo apt-get install libusb-1.0-0'"; \
	    exit 1; \
	  fi; \
	fi
	@# headless Chromium: the explorer's and the installer sheet's browser tests drive it
	@if ! command -v chromium >/dev/null; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing chromium (browser tests of the explorer and the installer sheet)"; \
	    (apt-get install -y -q chromium >/dev/null 2>&1 || \
	     (apt-get update -q >/dev/null && apt-get install -y -q chromium >/dev/null)); \
	  else \
	    echo "browser tests need Chromium: run 'sudo apt-get install chromium'"; \
	  fi; \
	fi
	@# poppler's pdftoppm/pdftotext: the sheet tests render sheet.pdf to PNG and read its text
	@if ! command -v pdftoppm >/dev/null; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing poppler-utils (the installer sheet's PDF tests)"; \
	    (apt-get install -y -q poppler-utils >/dev/null 2>&1 || \
	     (apt-get update -q >/dev/null && apt-get install -y -q poppler-utils >/dev/null)); \
	  else \
	    echo "the sheet's PDF tests need poppler-utils: run 'sudo apt-get install poppler-utils'"; \
	  fi; \
	fi

test: setup
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup tests $(foreach p,$(PLUGINS),$(dir $(p))tests)

demo: setup
	$(BIN)/lmplace maps make symmetric --out $(DEMO_OUT)/symmetric
	$(BIN)/lmplace place $(DEMO_OUT)/symmetric/map.yaml --placer greedy --extend-to 150 \
	  --out $(DEMO_OUT)/place
	$(BIN)/lmplace study run examples/quick.toml --out $(DEMO_OUT)/quick
	@echo "demo: layout in $(DEMO_OUT)/place/, study report in $(DEMO_OUT)/quick/report/report.md"
	@# the report's last lines are the headline: greedy's fraction at the last step, the tests' p
	$(BIN)/lmplace study report $(DEMO_OUT)/quick

bench: setup
	$(BIN)/python benchmarks/run.py

lint: setup
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) $(DEMO_OUT) .pytest_cache
