# slider-chain: every target creates/uses the virtual environment in $(VENV).
VENV   ?= .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip
STAMP  := $(VENV)/.installed
OUT    ?= demo_out

.PHONY: setup demo test test-slow bench profile reproduce-full reproduce-report agents-train agents-evaluate agents-random-train agents-random-evaluate agents-v1-train agents-v1-imitate agents-v1-probe agents-v1-adapt agents-v1-adapt-linear agents-v1-land agents-v1-identify-rest agents-v1-free-probe agents-v1-evaluate clean-cache clean

setup: $(STAMP)

# torch first, pinned, so that no dependency pulls a multi-GB CUDA build; then the project
# with every extra ("all" includes zoo: rl-zoo3, whose test runs it as a client), all versions pinned
# by constraints.txt: the README's install, command for command.
$(STAMP): pyproject.toml constraints.txt
	python3 -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	$(PIP) install -q torch==2.13.0
	$(PIP) install -q -c constraints.txt -e ".[all]"
	touch $(STAMP)

# The main job: a quick reproduction of the paper (figures + REPRODUCTION.md) and a short
# agent run (training + evaluation table), all under $(OUT)/.
demo: setup
	$(VENV)/bin/slider-chain demo --out $(OUT)

# The default test suite (< 10 minutes on 2 cores); CI runs exactly this.
test: setup
	$(PY) -m pytest -q -n 2 --timeout 900

# Long statistical tests and end-to-end runs.
test-slow: setup
	$(PY) -m pytest -q -n 2 -m slow --timeout 7200

bench: setup
	$(PY) benchmarks/run.py

# Where the exact solver's time goes, per event and per cluster size (also the last part of bench).
profile: setup
	$(PY) benchmarks/profile_solver.py

# The paper's lengths (~8 core-hours); resumable: rerun to continue after a stop or a kill.
reproduce-full: setup
	$(VENV)/bin/slider-chain reproduce --full --out examples/reproduction

# Redraw REPRODUCTION.md from the store without simulating (incomplete figures listed as pending).
reproduce-report: setup
	$(VENV)/bin/slider-chain reproduce --full --draw-only --out examples/reproduction

# The committed agents: 3 seeds x {PPO, SAC} x {unjam, position} with the budgets of
# agents/hyperparams/*.yml (one core each; ~3.5 h in total on this machine), then the models
# (model.zip, vecnormalize.json, run.json, eval/) are copied to agents/models/. --force: a run
# directory left by an earlier invocation is trained again from scratch.
SEEDS ?= 1 2 3
agents-train: setup
	for algo in ppo sac; do for task in unjam position; do for s in $(SEEDS); do \
	  NUMBA_NUM_THREADS=1 $(VENV)/bin/slider-chain train --algo $$algo --task $$task --seed $$s \
	    --out runs/$${algo}_$${task}_s$$s --eval-freq $$([ $$task = unjam ] && echo 5000 || echo 10000) \
	    --no-progress-bar --force || exit 1; \
	  mkdir -p agents/models/$${algo}_$${task}_s$$s/eval; \
	  cp runs/$${algo}_$${task}_s$$s/model.zip runs/$${algo}_$${task}_s$$s/vecnormalize.json \
	     runs/$${algo}_$${task}_s$$s/run.json agents/models/$${algo}_$${task}_s$$s/; \
	  cp runs/$${algo}_$${task}_s$$s/eval/*.npz agents/models/$${algo}_$${task}_s$$s/eval/; \
	done; done; done

# The evaluation tables of agents/results/ (and the README): every policy on the 128 eval states
# (the only target that writes agents/results: evaluate writes to ./slider-chain-out by default);
# the searches and episodes run on two processes and are cached per state; then the learning curves.
agents-evaluate: setup
	NUMBA_NUM_THREADS=1 $(VENV)/bin/slider-chain evaluate --task unjam --out agents/results --rows-dir slider_env/benchmark/reference/SliderChain-v0 --workers 2 \
	  --policy best-fixed --policy eq11 --policy tension \
	  --policy "PPO=agents/models/ppo_unjam_s*/model.zip" --policy "SAC=agents/models/sac_unjam_s*/model.zip" \
	  --policy per-state
	NUMBA_NUM_THREADS=1 $(VENV)/bin/slider-chain evaluate --task position --out agents/results --rows-dir slider_env/benchmark/reference/SliderChainPosition-v0 --workers 2 \
	  --policy best-fixed --policy best-fixed:0.15 --policy eq11 --policy tension \
	  --policy "PPO=agents/models/ppo_position_s*/model.zip" --policy "SAC=agents/models/sac_position_s*/model.zip" \
	  --policy per-state --reference best-fixed:0.15
	$(VENV)/bin/slider-chain evaluate --task unjam --curves "agents/models/*_unjam_s*" --out agents/results --force
	$(VENV)/bin/slider-chain evaluate --task position --curves "agents/models/*_position_s*" --out agents/results --force

# The agents of the randomised chains: the whole grid (algorithm x task x observation x seed,
# budgets in agents/hyperparams/*_random_*.yml), two runs at a time on one core each, through the
# local pool (add ENGINE=ray [ADDRESS=auto] for a cluster). Resumable: stop it at any moment and
# run it again; completed runs are skipped. Each completed run's model files are copied to
# agents/models/<run>/.
ENGINE ?= local
ADDRESS ?=
agents-random-train: setup
	NUMBA_NUM_THREADS=1 $(VENV)/bin/slider-chain train-grid --out runs/random --workers 2 --engine $(ENGINE) \
	  $(if $(ADDRESS),--address $(ADDRESS)) --models agents/models --pairs

# The tables of agents/results/random_*_table.md (and the README): every baseline, ceiling and
# learned policy on eval entries 0-383 and the 512 extrapolation entries; then the learning curves.
agents-random-evaluate: setup
	NUMBA_NUM_THREADS=1 $(VENV)/bin/slider-chain evaluate --task random_unjam --out agents/results --rows-dir slider_env/benchmark/reference/SliderChainRandom-v0 --workers 2 \
	  --policy best-fixed --policy oracle --policy eq11 --policy probe --policy start-theta \
	  --policy "PPO full=agents/models/random_unjam_ppo_full_s*/model.zip" \
	  --policy "SAC full=agents/models/random_unjam_sac_full_s*/model.zip" \
	  --policy "PPO partial=agents/models/random_unjam_ppo_partial_s*/model.zip" \
	  --policy "RecurrentPPO partial=agents/models/random_unjam_ppo_lstm_partial_s*/model.zip" \
	  --policy "SAC partial=agents/models/random_unjam_sac_partial_s*/model.zip" \
	  --policy "SAC full, 512 pairs=agents/models/random_unjam_sac_full_pairs512_s*/model.zip" \
	  --policy per-state --policy planner
	NUMBA_NUM_THREADS=1 $(VENV)/bin/slider-chain evaluate --task random_position --out agents/results --rows-dir slider_env/benchmark/reference/SliderChainRandomPosition-v0 --workers 2 \
	  --policy best-fixed --policy best-fixed:0.15 --policy oracle --policy eq11 --policy probe --policy start-theta \
	  --policy "PPO full=agents/models/random_position_ppo_full_s*/model.zip" \
	  --policy "SAC full=agents/models/random_position_sac_full_s*/model.zip" \
	  --policy per-state --policy planner
	$(VENV)/bin/slider-chain evaluate --task random_unjam --curves "agents/models/random_unjam_*" --out agents/results --force
	$(VENV)/bin/slider-chain evaluate --task random_position --curves "agents/models/random_position_*" --out agents/results --force

# The v1 benchmark (settled starts): the v1 grid (SAC full on both tasks, PPO and SAC on the
# partial view of unjam; 3 seeds; agents/hyperparams/*_v1*.yml), resumable as above.
agents-v1-train: setup
	NUMBA_NUM_THREADS=1 $(VENV)/bin/slider-chain train-grid --grid v1 --out runs/v1 --workers 2 --engine $(ENGINE) \
	  $(if $(ADDRESS),--address $(ADDRESS)) --models agents/models

# The v1 imitation students (agents/models/random_position_v1_imitate_*, 3 seeds each): the
# planner's (BC on 512 train entries; BC + one DAgger round on 128) and the probing rule's (two
# stacked, standardised observations, BC + 3 DAgger rounds on 512 entries, whole episodes labelled).
agents-v1-imitate: setup
	for s in 1 2 3; do NUMBA_NUM_THREADS=1 $(VENV)/bin/slider-chain imitate --task random_position_v1 --n-states 512 \
	  --dagger 0 --seed $$s --workers 2 --out agents/models/random_position_v1_imitate_bc_s$$s || exit 1; \
	  NUMBA_NUM_THREADS=1 $(VENV)/bin/slider-chain imitate --task random_position_v1 --n-states 128 --dagger 1 \
	  --seed $$s --workers 2 --out agents/models/random_position_v1_imitate_dagger_s$$s || exit 1; done
	for s in 1 2 3; do NUMBA_NUM_THREADS=1 $(VENV)/bin/slider-chain imitate --task random_position_v1 --expert probe \
	  --frame-stack 2 --norm-obs --n-states 512 --dagger 3 --label-steps 200 --epochs 100 --seed $$s --workers 2 \
	  --out agents/models/random_position_v1_imitate_probe_s$$s || exit 1; done

# SAC on the probe's response (agents/models/random_*_v1_sac_probe_s*, 3 seeds per task): every
# episode starts with a forced probe of 2A = 5e-4 and the observation is the last two views
# (agents/probe_first.py), with the task's v1 settings. Unjam: 3e4 steps, then continued to 6e4
# (its curve still fell at 3e4; a resumed run re-seeds, so the two stages are what reproduces
# it); position: 5e4 steps.
PROBE_RUN = runs/v1/random_$${t}_v1_sac_probe_s$$s
agents-v1-probe: setup
	for t in unjam position; do for s in 1 2 3; do \
	  for n in $$(if [ $$t = unjam ]; then echo 30000 60000; else echo 50000; fi); do \
	  NUMBA_NUM_THREADS=1 $(VENV)/bin/slider-chain train --algo sac --task random_$${t}_v1 --probe 5e-4 \
	  --timesteps $$n --seed $$s --resume --checkpoint-freq 10000 --eval-freq 10000 --numba-threads 1 \
	  --no-progress-bar --out $(PROBE_RUN) || exit 1; done; \
	  mkdir -p agents/models/random_$${t}_v1_sac_probe_s$$s/eval; \
	  cp $(PROBE_RUN)/model.zip $(PROBE_RUN)/vecnormalize.json $(PROBE_RUN)/run*.json \
	     agents/models/random_$${t}_v1_sac_probe_s$$s/; \
	  cp $(PROBE_RUN)/eval/*.npz agents/models/random_$${t}_v1_sac_probe_s$$s/eval/; done; done

# SAC with the probe as an action (agents/models/random_*_v1_sac_{free_probe,released}_s*, 3 seeds
# per task): the last two views as with a probe, nothing forced (train --pair-view), the task's v1
# settings; unjam 6e4 steps, position 5e4. Released: the forced-probe runs (agents-v1-probe)
# continued 3e4 steps with the probe released (--init-from, the first action on a log scale).
# Unjam also one seed with the first action on a log scale (--log-start). Then their rows added to
# the committed tables and the report of what each agent probed (probe_sizes_random_*_v1.md).
SAC_RUN = runs/v1/random_$${t}_v1_sac_$${v}_s$$s
SAC_MODEL = agents/models/random_$${t}_v1_sac_$${v}_s$$s
COPY_RUN = mkdir -p $(SAC_MODEL)/eval && cp $(SAC_RUN)/model.zip $(SAC_RUN)/vecnormalize.json $(SAC_RUN)/run.json \
  $(SAC_MODEL)/ && cp $(SAC_RUN)/eval/*.npz $(SAC_MODEL)/eval/
SAC_V1 = NUMBA_NUM_THREADS=1 $(VENV)/bin/slider-chain train --algo sac --task random_$${t}_v1 --seed $$s --resume \
  --checkpoint-freq 10000 --eval-freq 10000 --numba-threads 1 --no-progress-bar --out $(SAC_RUN)
PROBE_SIZES = --policy "SAC full=agents/models/random_TASK_v1_sac_full_s*/model.zip" \
  --policy "SAC probe (a forced 5e-4 probe)=agents/models/random_TASK_v1_sac_probe_s*/model.zip" \
  --policy "SAC, the probe as an action=agents/models/random_TASK_v1_sac_free_probe_s*/model.zip" \
  --policy "SAC, the probe released=agents/models/random_TASK_v1_sac_released_s*/model.zip"
agents-v1-free-probe: setup
	for t in unjam position; do for s in 1 2 3; do v=free_probe; \
	  $(SAC_V1) --pair-view --timesteps $$(if [ $$t = unjam ]; then echo 60000; else echo 50000; fi) || exit 1; \
	  $(COPY_RUN) || exit 1; v=released; \
	  $(SAC_V1) --pair-view --log-start --init-from agents/models/random_$${t}_v1_sac_probe_s$$s/model.zip \
	    --timesteps 30000 || exit 1; $(COPY_RUN) || exit 1; done; done
	t=unjam; s=1; v=log_start; $(SAC_V1) --pair-view --log-start --timesteps 60000 && $(COPY_RUN)
	for t in unjam position; do \
	  NUMBA_NUM_THREADS=1 $(VENV)/bin/slider-chain evaluate --task random_$${t}_v1 --add --force --out agents/results \
	    --rows-dir slider_env/benchmark/reference/SliderChainRandom$$(if [ $$t = position ]; then echo Position; fi)-v1 \
	    --workers 2 --replicas 3 \
	    --policy "SAC, the probe as an action=agents/models/random_$${t}_v1_sac_free_probe_s*/model.zip" \
	    --policy "SAC, the probe released=agents/models/random_$${t}_v1_sac_released_s*/model.zip" || exit 1; done
	$(PY) -m slider_chain_agents.probe_sizes --task random_unjam_v1 --out agents/results --force $(subst TASK,unjam,$(PROBE_SIZES)) \
	  --policy "SAC, the probe as an action, log-scaled first action (1 seed)=agents/models/random_unjam_v1_sac_log_start_s1/model.zip" \
	  --policy adapt-linear
	$(PY) -m slider_chain_agents.probe_sizes --task random_position_v1 --out agents/results --force \
	  $(subst TASK,position,$(PROBE_SIZES)) --policy land

# The adaptive (RMA) agent of v1 unjam: its fit (cached) and learning curve over the train
# entries, its row added to the committed table (the other rows kept as they are), its module
# committed, and the position task's one-swing landing windows (the bound of a one-swing reader).
agents-v1-adapt: setup
	$(VENV)/bin/slider-chain fit-adapt --task random_unjam_v1 --curve --out agents/results --force
	NUMBA_NUM_THREADS=1 $(VENV)/bin/slider-chain evaluate --task random_unjam_v1 --add --force --out agents/results \
	  --rows-dir slider_env/benchmark/reference/SliderChainRandom-v1 --workers 2 --replicas 3 --policy adapt
	$(PY) -m slider_chain_agents.adapt_fit --commit agents/models/random_unjam_v1_adapt --force
	$(PY) -m slider_chain_agents.windows --out agents/results --force
	$(PY) -m slider_chain_agents.windows --probe 5e-4 --out agents/results --force

# The adaptive agent with a linear base (ridge + trees on its residual, spec adapt-linear): its fit
# (the probe the trees' fit chose), its row added to the committed table, its module committed.
agents-v1-adapt-linear: setup
	$(VENV)/bin/slider-chain fit-adapt --task random_unjam_v1 --base linear --curve --out agents/results --force
	NUMBA_NUM_THREADS=1 $(VENV)/bin/slider-chain evaluate --task random_unjam_v1 --add --force --out agents/results \
	  --rows-dir slider_env/benchmark/reference/SliderChainRandom-v1 --workers 2 --replicas 3 --policy adapt-linear
	$(PY) -m slider_chain_agents.adapt_fit --base linear --commit agents/models/random_unjam_v1_adapt_linear --force

# The learned lander of v1 position (spec land): its fit (the training chains' landing windows,
# cached in chunks) and learning curve, its row added to the committed table, its module committed;
# then the DAgger round measured (not the committed lander: its curve beside), and what a one-swing
# reader needs from the context, measured on the same windows (~19 minutes).
agents-v1-land: setup
	$(VENV)/bin/slider-chain fit-land --task random_position_v1 --curve --out agents/results --force
	NUMBA_NUM_THREADS=1 $(VENV)/bin/slider-chain evaluate --task random_position_v1 --add --force --out agents/results \
	  --rows-dir slider_env/benchmark/reference/SliderChainRandomPosition-v1 --workers 2 --replicas 3 --policy land
	$(PY) -m slider_chain_agents.lander_fit --commit agents/models/random_position_v1_land --force
	$(VENV)/bin/slider-chain fit-land --task random_position_v1 --dagger-rounds 1 --curve --out agents/results --force
	$(PY) -m slider_chain_agents.context_value --out agents/results --force

# The rest-checked identifying planner (spec identify-rest, not learned): its rows added to both v1
# tables (the other rows kept as they are).
agents-v1-identify-rest: setup
	NUMBA_NUM_THREADS=1 $(VENV)/bin/slider-chain evaluate --task random_unjam_v1 --add --force --out agents/results \
	  --rows-dir slider_env/benchmark/reference/SliderChainRandom-v1 --workers 2 --replicas 3 --policy identify-rest
	NUMBA_NUM_THREADS=1 $(VENV)/bin/slider-chain evaluate --task random_position_v1 --add --force --out agents/results \
	  --rows-dir slider_env/benchmark/reference/SliderChainRandomPosition-v1 --workers 2 --replicas 3 --policy identify-rest

# The v1 tables (agents/results/random_*_v1_table.md): every baseline (the supervised one and the
# ladder included), the model-based agent, the learned rows (3 seeds pooled), the bound and the
# ceiling, each (state, policy) at 3 replicas with perturbed actions; the leak report; the curves.
# Position: the first 128 extrapolation entries, to keep the table within a few core-hours.
agents-v1-evaluate: setup
	NUMBA_NUM_THREADS=1 $(VENV)/bin/slider-chain evaluate --task random_unjam_v1 --out agents/results --rows-dir slider_env/benchmark/reference/SliderChainRandom-v1 --workers 2 --replicas 3 \
	  --policy best-fixed --policy oracle --policy eq11 --policy probe --policy ladder --policy supervised --policy model \
	  --policy "SAC full=agents/models/random_unjam_v1_sac_full_s*/model.zip" \
	  --policy "PPO partial=agents/models/random_unjam_v1_ppo_partial_s*/model.zip" \
	  --policy "SAC partial=agents/models/random_unjam_v1_sac_partial_s*/model.zip" \
	  --policy probe-read --policy "SAC probe=agents/models/random_unjam_v1_sac_probe_s*/model.zip" \
	  --policy identify --policy adapt --policy per-state --policy planner
	NUMBA_NUM_THREADS=1 $(VENV)/bin/slider-chain evaluate --task random_position_v1 --out agents/results --rows-dir slider_env/benchmark/reference/SliderChainRandomPosition-v1 --workers 2 --replicas 3 \
	  --n-extrap 128 --policy best-fixed --policy oracle --policy eq11 --policy probe --policy supervised \
	  --policy model --policy "SAC full=agents/models/random_position_v1_sac_full_s*/model.zip" \
	  --policy "imitation, BC (512 entries)=agents/models/random_position_v1_imitate_bc_s*/model.zip" \
	  --policy "imitation, BC + DAgger (128 entries)=agents/models/random_position_v1_imitate_dagger_s*/model.zip" \
	  --policy "imitation of the probing rule (2 frames)=agents/models/random_position_v1_imitate_probe_s*/model.zip" \
	  --policy "SAC probe=agents/models/random_position_v1_sac_probe_s*/model.zip" \
	  --policy identify --policy per-state --policy planner
	$(VENV)/bin/slider-chain leak --task random_unjam --task random_unjam_v1 --task random_position_v1 \
	  --amplitude random_unjam_v1 random_position_v1 \
	  --workers 2 --out agents/results
	$(VENV)/bin/slider-chain evaluate --task random_unjam_v1 --curves "agents/models/random_unjam_v1_*" --out agents/results --force
	$(VENV)/bin/slider-chain evaluate --task random_position_v1 --curves "agents/models/random_position_v1_*" --out agents/results --force

# This documentation site (mkdocs-material + mkdocstrings; docs/, mkdocs.yml) into site/
# (git-ignored), built strictly: a warning is an error. `.venv/bin/mkdocs serve` previews it.
.PHONY: docs
docs: setup
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --site-dir site

# numba's on-disk cache does not notice edits of a jitted function's callees in other files:
# clear it after changing a kernel.
clean-cache:
	find slider_env -name '*.nbi' -delete -o -name '*.nbc' -delete

clean: clean-cache
	rm -rf $(VENV) $(OUT) .pytest_cache
