# Segmentation training, included from the top Makefile.
#   make train          the recipe: render the cache, train SepUNet with a fixed seed, export,
#                       record the SHA-256 (about 45 min on 2 cores; resumes an interrupted run)
#   make train-compare  the short-budget comparison against DeepLab v3+ / ResNet-18 (models/README.md)
#   make train-finetune, train-finetune-looks, -looks2 … -looks10: the rounds behind the shipped model
#                       (rounds 1-2 ran with generator 1.0, round 3 with 1.1, round 4 with 1.2, round 6 with 1.3,
#                       rounds 7 and 8 with 1.5, round 9 with 1.6, round 13 with 1.7, round 14 with 1.8, round 15
#                       with 1.9, round 16 with 1.10; rounds 5, 10, 11 and 12 were not shipped): today's code renders
#                       1.10 for all of them, so a rerun gives a
#                       model of the same recipe, not these exact weights
#   make train-spine    the spine pass's strip network (training/strip.py; shipped from generator 1.7, whose spine
#                       1.8 draws the same and 1.9 with its end vertebrae sometimes stained)
#   make export-models  the shipped networks exported again from models/*.pt, their hashes recorded
PYTHON ?= python3
VENV ?= .venv
BIN ?= $(VENV)/bin
TRAIN_OUT ?= data/run_sepunet
TRAIN_SEED ?= 20261213
SEGMENT_MODEL ?= models/segment_sepunet.onnx
TRAIN_ARGS ?=  # e.g. TRAIN_ARGS="--steps 6000 --scenes 3000" for a longer run than the 45-minute recipe

.PHONY: train train-compare train-venv train-spine export-models

TRAIN_STAMP := $(VENV)/.installed-train

# once per pyproject.toml, as the top Makefile's stamp: an editable install builds in an isolated
# environment that fetches setuptools, so a reinstall on every run would need a package index
$(TRAIN_STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -e '.[train]'
	touch $(TRAIN_STAMP)

train-venv: $(TRAIN_STAMP)

train: train-venv
	$(BIN)/python -m training.train --out $(TRAIN_OUT) --seed $(TRAIN_SEED) --resume $(TRAIN_ARGS) --export $(SEGMENT_MODEL)
	cp $(TRAIN_OUT)/final.pt $(SEGMENT_MODEL:.onnx=.pt)

train-compare: train-venv
	$(BIN)/python -m training.compare --out data/compare

# The spine pass's strip network (training/strip.py): 1 200 scenes of the generator, 8 000 steps, about
# 20 minutes on 2 cores; exports models/spine_strip.onnx, records its hash in edge/segment/shipped.py and
# keeps the weights as models/spine_strip.pt (for make export-models).
train-spine: train-venv
	$(BIN)/python -m training.strip --out data/run_strip --steps 8000 --export models/spine_strip.onnx

# The shipped networks exported again from their weights (models/*.pt) and their hashes recorded: what a
# change to training/export.py needs; the networks and their outputs stay the same.
export-models: train-venv
	$(BIN)/python -m training.export models/segment_sepunet.pt models/segment_sepunet.onnx --record
	$(BIN)/python -m training.export models/spine_strip.pt models/spine_strip.onnx --record

# The fine-tuning rounds behind the shipped model, each from the previous round's weights at a lower peak lr,
# full resolution, warm-up 30, cosine, on a cache of its own:
#   $(call finetune,OUT,INIT,SCENES,FIRST_SEED,STEPS,PEAK_LR,SEED)
# exports the run into models/ (its hash recorded); finetune_run trains only, for the runs of a round whose
# shipped weights are the mean of several (exported once, after training.soup).
define finetune_run
	$(BIN)/python -m training.train --out $(1) --init $(2) --scenes $(3) --scene-seed $(4) --steps $(5) \
	  --lr $(6) --warmup 30 --low-res-frac 0 --seed $(7) --resume
endef
define finetune
	$(call finetune_run,$(1),$(2),$(3),$(4),$(5),$(6),$(7)) --export $(SEGMENT_MODEL)
	cp $(1)/final.pt $(SEGMENT_MODEL:.onnx=.pt)
endef
.PHONY: train-finetune train-finetune-looks train-finetune-looks2 train-finetune-looks3 train-finetune-looks4 \
  train-finetune-looks5 train-finetune-looks6 train-finetune-looks7 train-finetune-looks8 train-finetune-looks9 \
  train-finetune-looks10

# Round 2: the recipe's scenes again (the run used --time-budget-s 2000 on a loaded machine and stopped at step
# 1739; the step count is fixed here so that it is repeatable).
FT_OUT ?= data/run_ft
train-finetune: train-venv
	$(call finetune,$(FT_OUT),$(TRAIN_OUT)/final.pt,1000,1000000,1740,1.5e-3,7)

# Round 3: 600 scenes of generator 1.1 (the spine and rib looks added after the first two rounds); the run used
# --time-budget-s 1800 and the step count is where it stopped.
LOOKS_OUT ?= data/run_ft3
LOOKS_STEPS ?= 1600
train-finetune-looks: train-venv
	$(call finetune,$(LOOKS_OUT),$(FT_OUT)/final.pt,600,1100000,$(LOOKS_STEPS),1.5e-3,11)

# Round 4: 1 000 scenes of generator 1.2 (thinner spines, denser vertebra blocks).
LOOKS2_OUT ?= data/run_ft4
train-finetune-looks2: train-venv
	$(call finetune,$(LOOKS2_OUT),$(LOOKS_OUT)/final.pt,1000,1101000,1700,1.2e-3,13)

# Round 6 (round 5, on more scenes of 1.2, was not shipped): 1 000 scenes of generator 1.3 (a fourth spine look
# split by a wide canal line, pale shank and neck ends, ribs closer to the spine).
LOOKS3_OUT ?= data/run_ft6
train-finetune-looks3: train-venv
	$(call finetune,$(LOOKS3_OUT),$(LOOKS2_OUT)/final.pt,1000,1103000,1700,1.2e-3,17)

# Round 7: 1 000 scenes of generator 1.5 (1.4: dull grey-brown spine bone, pale bulges
# inside the band, fat patches against it; 1.5: the rib region's first and last bones on its edges).
LOOKS4_OUT ?= data/run_ft7
train-finetune-looks4: train-venv
	$(call finetune,$(LOOKS4_OUT),$(LOOKS3_OUT)/final.pt,1000,1104000,1700,1.2e-3,19)

# Round 8: 1 000 more scenes of generator 1.5.
LOOKS5_OUT ?= data/run_ft8
train-finetune-looks5: train-venv
	$(call finetune,$(LOOKS5_OUT),$(LOOKS4_OUT)/final.pt,1000,1105000,1700,1.0e-3,23)

# Round 9: 1 000 scenes of generator 1.6 (the spine band flush with the dorsal edge in 40 % of carcasses).
LOOKS6_OUT ?= data/run_ft9
train-finetune-looks6: train-venv
	$(call finetune,$(LOOKS6_OUT),$(LOOKS5_OUT)/final.pt,1000,1106000,1700,1.0e-3,29)

# Round 13: 1 000 scenes of generator 1.7 (the spine band deeper towards its ends), at a
# lower peak lr than round 9's (the step from 1.6 to 1.7 is one change of shape, not a new look).
LOOKS7_OUT ?= data/run_ft13
train-finetune-looks7: train-venv
	$(call finetune,$(LOOKS7_OUT),$(LOOKS6_OUT)/final.pt,1000,1108000,1700,6e-4,41)

# Round 14: two runs of round 13's recipe from round 13's weights, each on 1 000 scenes of generator 1.8 of its
# own (the rib region ends along its last and first ribs), and the mean of their weights (kept beside the runs,
# since round 15 starts from it).
LOOKS8_OUT ?= data/run_ft14
LOOKS8B_OUT ?= data/run_ft14b
LOOKS8_SOUP ?= $(LOOKS8_OUT)/soup.pt
train-finetune-looks8: train-venv
	$(call finetune_run,$(LOOKS8_OUT),$(LOOKS7_OUT)/final.pt,1000,1111000,1700,6e-4,42)
	$(call finetune_run,$(LOOKS8B_OUT),$(LOOKS7_OUT)/final.pt,1000,1112000,1700,6e-4,43)
	$(BIN)/python -m training.soup $(LOOKS8_OUT)/final.pt $(LOOKS8B_OUT)/final.pt --out $(LOOKS8_SOUP)
	cp $(LOOKS8_SOUP) $(SEGMENT_MODEL:.onnx=.pt)
	$(BIN)/python -m training.export $(SEGMENT_MODEL:.onnx=.pt) $(SEGMENT_MODEL) --record

# Round 15: round 13's recipe from round 14's weights on 1 000 scenes of generator 1.9 (the spine's end
# vertebrae sometimes blood-stained, where the column was sawn across).
LOOKS9_OUT ?= data/run_ft15
train-finetune-looks9: train-venv
	$(call finetune,$(LOOKS9_OUT),$(LOOKS8_SOUP),1000,1113000,1700,6e-4,44)

# Round 16, the shipped weights: two runs of round 13's recipe from round 15's weights, each on 1 000 scenes of
# generator 1.10 of its own (the rib region's first and last bones always on its edges), and the mean of the two.
LOOKS10_OUT ?= data/run_ft16
LOOKS10B_OUT ?= data/run_ft16b
train-finetune-looks10: train-venv
	$(call finetune_run,$(LOOKS10_OUT),$(LOOKS9_OUT)/final.pt,1000,1116000,1700,6e-4,46)
	$(call finetune_run,$(LOOKS10B_OUT),$(LOOKS9_OUT)/final.pt,1000,1117000,1700,6e-4,47)
	$(BIN)/python -m training.soup $(LOOKS10_OUT)/final.pt $(LOOKS10B_OUT)/final.pt --out $(SEGMENT_MODEL:.onnx=.pt)
	$(BIN)/python -m training.export $(SEGMENT_MODEL:.onnx=.pt) $(SEGMENT_MODEL) --record
