# Two commands on a fresh machine:  `make repro` (the paper's results)  and  `make test`.
VENV ?= .venv
PY := $(VENV)/bin/python
export PATH := $(abspath $(VENV))/bin:$(PATH)
export MPLBACKEND := Agg

.PHONY: setup test unit smoke repro studies systems paper-strict bench gallery readme tex lab browser lock clean-smoke

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml requirements.lock
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q "torch==2.13.0"   # CPU wheel; an unpinned torch pulls CUDA
	$(PY) -m pip install -q --require-hashes -r requirements.lock   # exact versions, hashes
	$(PY) -m pip install -q --no-deps -e .
	touch $@

lock: setup                 ## recompile requirements.lock from pyproject.toml (pip-tools)
	$(PY) -m pip install -q "pip-tools==7.*"
	$(VENV)/bin/pip-compile -q --generate-hashes --allow-unsafe --strip-extras \
	  --extra pipeline --extra test --extra lab --extra ray -o requirements.lock pyproject.toml
	$(PY) scripts/lockdigest.py --write

unit: setup                 ## fast tests, figure regression included (pytest-mpl)
	$(VENV)/bin/pytest

smoke: setup                ## the whole dvc pipeline on tiny budgets, every figure checked
	scripts/smoke.sh

test: unit smoke            ## what CI runs

repro: setup                ## the default profile: all four scenarios, figures, report
	dvc repro

studies: setup              ## the seed spread (every paper scenario over 3 seeds), the single-policy baseline, the density sweep
	dvc repro studies/dvc.yaml
	dvc repro --force --single-item density comparison   # the notebooks that draw the studies' results
	dvc repro

systems: setup              ## the systems beyond the paper's (the torque-limited pendulum, the inertial robot), planned and proved
	dvc repro systems/dvc.yaml
	dvc repro                  # the paper's pipeline the report needs (a no-op once it has run)
	dvc repro --force --single-item report   # the report, with the systems' figures and tables

paper-strict: setup         ## the paper's cold start and exact budget: every node from scratch, 1e6 PPO steps, no early stop
	dvc exp run -S node.init=scratch -S node.ppo.early_stop=false -S node.lyapunov.restarts=0

gallery: setup              ## refresh the README's snapshot of the figures and the numbers
	mkdir -p docs/gallery && cp paper/figures/*.png docs/gallery/
	$(PY) -c "import json, datetime; d = json.load(open('data/results.json')); \
	  t = json.load(open('benchmarks/repro.json')); \
	  json.dump({'date': datetime.date.today().isoformat(), 'scenarios': d, 'timings': t}, \
	  open('docs/results.json', 'w'), indent=1)"
	$(MAKE) readme

TEX_PACKAGES := latexmk texlive-latex-recommended texlive-latex-extra texlive-fonts-recommended poppler-utils
APT_INSTALL = SUDO=$$( [ "$$(id -u)" -eq 0 ] || echo sudo ); $$SUDO apt-get update -qq && \
  DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq --no-install-recommends
tex:                        ## a TeX distribution for the report's PDF (Debian/Ubuntu, apt)
	@command -v latexmk > /dev/null && command -v pdftotext > /dev/null || \
	  { $(APT_INSTALL) $(TEX_PACKAGES); }

LAB_SETTINGS := $(VENV)/share/jupyter/lab/settings
lab: setup                  ## JupyterLab on the repo: notebooks/*.py open as notebooks (jupytext)
	mkdir -p $(LAB_SETTINGS) && cp scripts/lab_overrides.json $(LAB_SETTINGS)/overrides.json
	$(VENV)/bin/jupyter lab --notebook-dir=. $(if $(filter 0,$(shell id -u)),--allow-root,)

browser:                    ## Chromium, for the smoke pipeline's JupyterLab check (Debian, apt)
	@command -v chromium > /dev/null || { $(APT_INSTALL) chromium; }

readme: setup               ## the README's results block from docs/results.json
	$(PY) scripts/readme.py

bench: setup                ## reference SB3 setup vs ours, per stage (issue: fast synthesis)
	$(PY) -m lyapgraph bench --center 0 0 4 4 --workers-nodes 4 --stack-nodes 8
