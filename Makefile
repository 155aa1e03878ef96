# The two set-up commands a newcomer needs: `make demo` (the main job: the stacking benchmark's quick preset)
# and `make test` (the linter, then the suite).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test demo-models

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/daft-control stacking --preset quick --out outputs/demo/control \
		--rerun outputs/demo/control/plans.rrd --overwrite

# Rebuilds the world model that `make demo` plans with (control/checkpoints/stacking_daft.ckpt): symbolic
# stacking data, then steps 1, 2.1 and 2.2 (about 15 minutes on 2 cores).
WM := outputs/wm_scenes
demo-models: $(STAMP)
	$(BIN)/daft-data generate stacking --image-size 32 --workers 2 --num-blocks 1 --episodes 200 --steps 10 --seed 10 --out $(WM)/stacking_single.h5
	$(BIN)/daft-data generate stacking --image-size 32 --workers 2 --num-blocks 2-4 --episodes 1000 --steps 10 --seed 11 --out $(WM)/stacking_multi10.h5
	$(BIN)/daft-data generate stacking --image-size 32 --workers 2 --num-blocks 2-4 --episodes 100 --steps 20 --seed 12 --out $(WM)/stacking_test20.h5
	# the shipped control checkpoint's recipe: plain outputs, learned self edges, edge effects under hard masks
	$(BIN)/daft-bench worldmodel scenes --single $(WM)/stacking_single.h5 \
		--multi $(WM)/stacking_multi10.h5 --test $(WM)/stacking_test20.h5 --attributes x y z colour \
		--hidden mass --context 10 --horizon 10 --seeds 0 --out outputs/wm_control --threads 1 --resume --overwrite \
		--no-residual --no-self-edges --effect-masks hard --models "GNN baseline" "MLP baseline"
	$(BIN)/python -m control.export outputs/wm_control/seed0/step22/last.ckpt control/checkpoints/stacking_daft.ckpt --overwrite

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q
