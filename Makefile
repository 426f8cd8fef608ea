# make run: set up .venv and run the main job; make test: set up .venv and run the tests.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
# torch first, pinned, so that no other build is ever pulled (these lie on this machine's disk)
TORCH_SPEC ?= torch==2.14.1 torchvision==0.29.1
STAMP := $(VENV)/.installed-$(shell echo '$(TORCH_SPEC)' | tr -c 'a-zA-Z0-9.' '_')

.PHONY: install run study test

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q $(TORCH_SPEC)
	$(PY) -m pip install -q -e '.[dev]' $(TORCH_SPEC)
	touch $(STAMP)

install: $(STAMP)

# The main job: build the default world (if data/small holds none), train Loc-FloDiff(GT), roll it out
# next to Loc-A*(GT) and the route follower (its route prior alone) on every test episode, each with and
# without bump memory, print the tables side by side, the policy against the follower pair by pair and the
# ablation of bump memory and of the network (each against the full agent).
RUN := outputs/quickstart/$(shell date +%Y-%m-%d_%H-%M-%S)
EVAL := $(PY) -m flona.evaluate
run: install
	$(PY) -m flona.train +experiment=loc_gt hydra.run.dir=$(RUN)/train_loc_gt
	$(EVAL) +experiment=loc_astar_gt hydra.run.dir=$(RUN)/eval_loc_astar_gt
	$(EVAL) +experiment=loc_astar_gt evaluation.loc_astar.bump_radius=0.3 hydra.run.dir=$(RUN)/eval_loc_astar_gt_bump
	$(EVAL) +experiment=route_gt hydra.run.dir=$(RUN)/eval_route_gt
	$(EVAL) +experiment=route_gt evaluation.bump_radius=0 hydra.run.dir=$(RUN)/eval_route_gt_nobump
	$(EVAL) +experiment=loc_gt ckpt_path=$(RUN)/train_loc_gt/checkpoints/last.ckpt hydra.run.dir=$(RUN)/eval_loc_gt
	$(EVAL) +experiment=loc_gt ckpt_path=$(RUN)/train_loc_gt/checkpoints/last.ckpt evaluation.bump_radius=0 \
		hydra.run.dir=$(RUN)/eval_loc_gt_nobump
	$(PY) -m flona.report $(RUN)/eval_loc_astar_gt $(RUN)/eval_loc_astar_gt_bump $(RUN)/eval_route_gt_nobump \
		$(RUN)/eval_route_gt $(RUN)/eval_loc_gt_nobump $(RUN)/eval_loc_gt --out $(RUN)/results.md
	$(PY) -m flona.report compare $(RUN)/eval_loc_gt $(RUN)/eval_route_gt --out $(RUN)/loc_gt_vs_route.md
	$(PY) -m flona.report compare $(RUN)/eval_loc_gt_nobump $(RUN)/eval_route_gt_nobump \
		--out $(RUN)/loc_gt_vs_route_nobump.md
	$(PY) -m flona.report ablation $(RUN)/eval_loc_gt "without bump memory=$(RUN)/eval_loc_gt_nobump" \
		"without the network (the route follower)=$(RUN)/eval_route_gt" --out $(RUN)/ablation.md

# Every table of the paper: make study (study=quick, 144 minutes here), make study STUDY=smoke
STUDY ?= quick
study: install
	$(PY) -m flona.study study=$(STUDY)

test: install
	$(PY) -m pytest -q
