# The two set-up commands a newcomer needs: `make demo` (the main job: the stacking benchmark's quick preset)
# and `make test` (the linter, then the suite).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test demo-models sprites-models push-switch-models

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/daft-control stacking --preset quick --out outputs/demo/control \
		--rerun outputs/demo/control/plans.rrd --overwrite

# Rebuilds the world model that `make demo` plans with (control/checkpoints/stacking_daft.ckpt) and the shipped GNN
# baseline (control/checkpoints/stacking_gnn.ckpt): symbolic stacking data, then steps 1, 2.1 and 2.2 (about 15
# minutes on 2 cores).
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
	$(BIN)/python -m control.export outputs/wm_control/seed0/gnn/last.ckpt control/checkpoints/stacking_gnn.ckpt --overwrite

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

# The sprite world models that `daft-control sprites train` imagines in (outputs/sprites_wm/bench/seed0/: step 1,
# step 2.1, step 2.2, the GNN and MLP baselines) from 18k real transitions of the `free` task (about 40 minutes on 2 cores).
SW := outputs/sprites_wm
sprites-models: $(STAMP)
	$(BIN)/daft-data generate sprites --task free --image-size 32 --steps 30 --num-objects 1 --episodes 300 --seed 0 --workers 2 --out $(SW)/s1.h5
	$(BIN)/daft-data generate sprites --task free --image-size 32 --steps 30 --num-objects 1-3 --episodes 300 --seed 1 --workers 2 --out $(SW)/sm.h5
	$(BIN)/daft-data generate sprites --task free --image-size 32 --steps 30 --num-objects 1-3 --episodes 50 --seed 2 --workers 2 --out $(SW)/st.h5
	$(BIN)/daft-bench worldmodel scenes --configs sprites --single $(SW)/s1.h5 --multi $(SW)/sm.h5 --test $(SW)/st.h5 \
		--attributes x y vx vy --hidden mass friction --theta-dim 2 --effect-masks hard --seeds 0 \
		--models "GNN baseline" "MLP baseline" --out $(SW)/bench --threads 1 --resume --overwrite

# The Push & Switch world models that `daft-control push-switch train` imagines in (outputs/push_switch_wm/bench/seed0/:
# step 1, step 2.1, step 2.2 and the GNN baseline) from 47k real transitions of the exploration policy on the
# training tasks (about 75 minutes on 2 cores).
PS := outputs/push_switch_wm
push-switch-models: $(STAMP)
	$(BIN)/daft-data generate push_switch --push 1,0 --switch 0,1 --image-size 32 --episodes 400 --steps 100 --seed 0 --workers 2 --out $(PS)/single.h5
	$(BIN)/daft-data generate push_switch --push 1,0,2,0 --switch 0,1,0,2 --image-size 32 --episodes 500 --steps 50 --seed 1 --workers 2 --out $(PS)/multi.h5
	$(BIN)/daft-data generate push_switch --push 2 --switch 2 --split test --image-size 32 --episodes 60 --steps 50 --seed 2 --workers 2 --out $(PS)/test.h5
	$(BIN)/daft-bench worldmodel scenes --configs push_switch --single $(PS)/single.h5 --multi $(PS)/multi.h5 --test $(PS)/test.h5 \
		--attributes x y z vx vy vz angle vangle gap --hidden mass friction --theta-dim 2 --effect-masks hard --seeds 0 \
		--models "GNN baseline" --out $(PS)/bench --threads 1 --resume --overwrite
