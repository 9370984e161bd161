# Segmentation training (issue 4), included from the top Makefile.
#   make train          the recipe: render the cache, train SepUNet with a fixed seed, export,
#                       record the SHA-256 (about 45 min on 2 cores; resumes an interrupted run)
#   make train-compare  the short-budget comparison against DeepLab v3+ / ResNet-18 (models/README.md)
#   make train-finetune, train-finetune-looks, -looks2, -looks3, -looks4: the rounds behind the shipped model
#                       (rounds 1-2 ran with generator 1.0, round 3 with 1.1, round 4 with 1.2, round 6 with 1.3,
#                       round 7 with 1.5; round 5 was not shipped: today's code renders 1.5 for all of them, so only
#                       the last is reproduced exactly)
PYTHON ?= python3
VENV ?= .venv
BIN ?= $(VENV)/bin
TRAIN_OUT ?= data/run_sepunet
TRAIN_SEED ?= 20261213
SEGMENT_MODEL ?= models/segment_sepunet.onnx
TRAIN_ARGS ?=  # e.g. TRAIN_ARGS="--steps 6000 --scenes 3000" for a longer run than the 45-minute recipe

.PHONY: train train-compare train-venv

train-venv:
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -e '.[train]'

train: train-venv
	$(BIN)/python -m training.train --out $(TRAIN_OUT) --seed $(TRAIN_SEED) --resume $(TRAIN_ARGS) --export $(SEGMENT_MODEL)
	cp $(TRAIN_OUT)/final.pt $(SEGMENT_MODEL:.onnx=.pt)

train-compare: train-venv
	$(BIN)/python -m training.compare --out data/compare

# The second round that produced the shipped model: fine-tune the recipe's weights at a lower peak lr on the
# same cache (the shipped run used --time-budget-s 2000 on a loaded machine and stopped at step 1739;
# this target fixes the step count so it is repeatable).
FT_OUT ?= data/run_ft
.PHONY: train-finetune
train-finetune: train-venv
	$(BIN)/python -m training.train --out $(FT_OUT) --init $(TRAIN_OUT)/final.pt --scenes 1000 --steps 1740 \
	  --lr 1.5e-3 --warmup 30 --low-res-frac 0 --seed 7 --resume --export $(SEGMENT_MODEL)
	cp $(FT_OUT)/final.pt $(SEGMENT_MODEL:.onnx=.pt)

# The third round: the second round's weights fine-tuned on 600 scenes of generator 1.1 (the spine and rib
# looks added after the first two rounds; seeds 1 100 000 on, so a cache of its own). The shipped run used
# --time-budget-s 1800 on the 2-core machine; the step count below is where it stopped.
LOOKS_OUT ?= data/run_ft3
LOOKS_STEPS ?= 1600
.PHONY: train-finetune-looks
train-finetune-looks: train-venv
	$(BIN)/python -m training.train --out $(LOOKS_OUT) --init $(FT_OUT)/final.pt --scenes 600 --scene-seed 1100000 \
	  --steps $(LOOKS_STEPS) --lr 1.5e-3 --warmup 30 --low-res-frac 0 --seed 11 --resume --export $(SEGMENT_MODEL)
	cp $(LOOKS_OUT)/final.pt $(SEGMENT_MODEL:.onnx=.pt)

# The fourth round (the shipped weights): the third round's weights fine-tuned on 1 000 scenes of generator
# 1.2 (thinner spines, denser vertebra blocks), seeds 1 101 000 on. The shipped run used --time-budget-s 1800
# and finished its 1 700 steps inside it.
LOOKS2_OUT ?= data/run_ft4
.PHONY: train-finetune-looks2
train-finetune-looks2: train-venv
	$(BIN)/python -m training.train --out $(LOOKS2_OUT) --init $(LOOKS_OUT)/final.pt --scenes 1000 --scene-seed 1101000 \
	  --steps 1700 --lr 1.2e-3 --warmup 30 --low-res-frac 0 --seed 13 --resume --export $(SEGMENT_MODEL)
	cp $(LOOKS2_OUT)/final.pt $(SEGMENT_MODEL:.onnx=.pt)

# Round 6 (round 5, on more scenes of 1.2, was not shipped): the fourth round's weights fine-tuned
# on 1 000 scenes of generator 1.3 (a fourth spine look split by a wide canal line, pale shank and neck ends,
# ribs closer to the spine), seeds 1 103 000 on.
LOOKS3_OUT ?= data/run_ft6
.PHONY: train-finetune-looks3
train-finetune-looks3: train-venv
	$(BIN)/python -m training.train --out $(LOOKS3_OUT) --init $(LOOKS2_OUT)/final.pt --scenes 1000 --scene-seed 1103000 \
	  --steps 1700 --lr 1.2e-3 --warmup 30 --low-res-frac 0 --seed 17 --resume --export $(SEGMENT_MODEL)
	cp $(LOOKS3_OUT)/final.pt $(SEGMENT_MODEL:.onnx=.pt)

# Round 7, the shipped weights: round 6's weights fine-tuned on 1 000 scenes of generator 1.5 (1.4: dull grey-brown spine bone, pale
# bulges inside the band, fat patches against it; 1.5: the rib region's first and last bones on its edges),
# seeds 1 104 000 on.
LOOKS4_OUT ?= data/run_ft7
.PHONY: train-finetune-looks4
train-finetune-looks4: train-venv
	$(BIN)/python -m training.train --out $(LOOKS4_OUT) --init $(LOOKS3_OUT)/final.pt --scenes 1000 --scene-seed 1104000 \
	  --steps 1700 --lr 1.2e-3 --warmup 30 --low-res-frac 0 --seed 19 --resume --export $(SEGMENT_MODEL)
	cp $(LOOKS4_OUT)/final.pt $(SEGMENT_MODEL:.onnx=.pt)
