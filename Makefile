# sgcli: `make demo` runs the whole pipeline on the embedded synthetic default (no weights, no
# dataset, CPU), `make test` runs the tests. `make paper` reproduces the paper's tables on the
# real datasets: see docs/reproduce.md.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
SGCLI := $(BIN)/sgcli
STAMP := $(VENV)/.installed

DEMO_DIR ?= demo
DEMO_ROOT := $(DEMO_DIR)/graspnet
DEMO := --root $(DEMO_ROOT) --cache $(DEMO_DIR)/cache
DEMO_EPISODES ?= 100
# 16 classes: 8 train, 4 similar, 4 novel, two per 10i fold; half of the scenes are training scenes
DEMO_SCENES ?= 16
DEMO_FRAMES ?= 6
DEMO_CLASSES ?= 16
DEMO_SIZE ?= 320x240
DEMO_TRAIN_EPISODES ?= 200
# 16 epochs: the angle head leaves chance after about 150 steps (23 a epoch here; docs/experiments/grasp.md)
DEMO_EPOCHS ?= 16
# flips (and a translated crop) instead of FSG-Net's +-5 degree rotation, the code's default: on
# this data the angle head learns orientation with them (held-out within_30 0.62 against 0.43)
# and the heads beat the mask-axis rule on both test splits (docs/grasp.md)
DEMO_AUGMENT ?= flip
# extra train-heads options (the defaults: FSG-Net's targets, the loss on the labelled pixels)
DEMO_HEADS_OPTIONS ?=
DEMO_HEADS := $(DEMO_DIR)/cache/graspnet-kinect/classic+handcrafted/heads-cpu.pt

# The real datasets and checkpoints (never downloaded by sgcli).
CACHE ?= cache
DEVICE ?= cuda
EPISODES ?= 10000
SEG_EPISODES ?= 1000
HEADS_PRESET ?= paper
HEADS_EPOCHS ?= 30
SAM_MODEL ?= vit_h
GN := --root $(GRASPNET_ROOT) --cache $(CACHE)
# GSMR-CNN's grasp-to-instance rule (the reader's default too; written out: the protocol's choice)
OC := --root $(OCID_ROOT) --cache $(CACHE) --grasp-assignment bbox
SAM := --segmentator sam
PMF := --segmentator sam --embedder pmf --checkpoint $(PMF_CKPT) --device $(DEVICE)

# What each paper target needs: every variable is checked at once, and that its path exists, so
# one message says all that is missing.
WHAT_GRASPNET_ROOT := the folder holding GraspNet-1B's scenes/
WHAT_OCID_ROOT := the folder holding OCID-grasp's data_split/
WHAT_SAM_CKPT := the path of sam_vit_h_4b8939.pth
WHAT_PMF_CKPT := the path of PMF's md_full_128x128_dinosmall_fp16_lr5e-5/best.pth
# $(call need,VAR): a complaint about VAR (unset, or a path that does not exist), else nothing
need = $(if $($(1)),$(if $(wildcard $($(1))),,$(1)=$($(1)) does not exist: set it to $(WHAT_$(1));),$(1) is not set: $(WHAT_$(1));)
# $(call check,VARS): stop with every complaint about VARS in one message
check = $(if $(strip $(foreach v,$(1),$(call need,$(v)))),$(error $@ needs $(strip $(foreach v,$(1),$(call need,$(v)))) see docs/reproduce.md))
# SKIP_PROPOSE=1: the candidates were written elsewhere (e.g. as shards by a SLURM array).
PROPOSE = $(if $(SKIP_PROPOSE),@echo "skipping: sgcli propose",$(SGCLI) propose)

.PHONY: install test test-slurm lint demo clean graspnet10i graspnet-grasp ocid paper check-graspnet check-ocid check-paper

install: $(STAMP)

# Re-install when the project's dependencies change.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip setuptools wheel
	$(BIN)/python -m pip install --quiet -e ".[dev,mobile-sam]"
	# sam2 (the SAM 2 backend's extra) ships as source built against torch: built here with the
	# venv's torch, not in an isolated build environment (which would download torch again),
	# and without its optional CUDA extension
	SAM2_BUILD_CUDA=0 $(BIN)/python -m pip install --quiet --no-build-isolation -e ".[sam2]"
	touch $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -q

# The demo pipeline on a real single-node SLURM cluster (slurmctld + slurmd + munged on localhost,
# started and stopped by the test) against a local run; installs slurm-wlm and munge (apt-get, root).
test-slurm: $(STAMP)
	tests/slurm/install.sh
	SGCLI_TEST_SLURM=1 $(BIN)/python -m pytest -q -rA -p no:cacheprovider tests/slurm

lint: $(STAMP)
	$(BIN)/ruff check sgcli tests benchmarks

# The pipeline on the synthetic default: synth -> propose classic -> score handcrafted (1 and 5
# shots) -> train-heads cpu -> evaluate, in 7 calls. Every stage is cached: a second run skips the
# work done.
demo: $(STAMP)
	$(SGCLI) synth $(DEMO_ROOT) --scenes $(DEMO_SCENES) --frames $(DEMO_FRAMES) --classes $(DEMO_CLASSES) --size $(DEMO_SIZE) --seed 0
	$(SGCLI) propose graspnet $(DEMO)
	$(SGCLI) score graspnet $(DEMO) --split train --shots 1 --episodes $(DEMO_TRAIN_EPISODES)
	$(SGCLI) score graspnet $(DEMO) --split 10i,similar,novel --fold all --shots 1,5 --episodes $(DEMO_EPISODES)
	$(SGCLI) train-heads graspnet $(DEMO) --preset cpu --epochs $(DEMO_EPOCHS) --augment $(DEMO_AUGMENT) $(DEMO_HEADS_OPTIONS)
	$(SGCLI) evaluate graspnet $(DEMO) --split 10i --fold all --shots 1,5
	$(SGCLI) evaluate graspnet $(DEMO) --split similar,novel --shots 1,5 --heads $(DEMO_HEADS)

check-graspnet:
	$(call check,GRASPNET_ROOT SAM_CKPT PMF_CKPT)

check-ocid:
	$(call check,OCID_ROOT SAM_CKPT PMF_CKPT)

check-paper:
	$(call check,GRASPNET_ROOT OCID_ROOT SAM_CKPT PMF_CKPT)

# Table I: Graspnet-10i mIoU, folds 0-3 x 1 and 5 shots, SAM + PMF.
graspnet10i: check-graspnet $(STAMP)
	$(PROPOSE) graspnet $(GN) --split 10i --fold 0 $(SAM) --sam-checkpoint $(SAM_CKPT) --sam-model $(SAM_MODEL) --device $(DEVICE)
	for k in 1 5; do for f in 0 1 2 3; do \
	  $(SGCLI) score graspnet $(GN) --split 10i --fold $$f --shots $$k --episodes $(SEG_EPISODES) $(PMF) || exit 1; \
	done; done
	$(SGCLI) evaluate graspnet $(GN) --split 10i --fold all --shots 1,5 --segmentator sam --embedder pmf

# Table II: grasping on similar and novel objects, 1 and 5 shots (heads trained on train).
graspnet-grasp: check-graspnet $(STAMP)
	for s in train similar novel; do \
	  $(PROPOSE) graspnet $(GN) --split $$s $(SAM) --sam-checkpoint $(SAM_CKPT) --sam-model $(SAM_MODEL) --device $(DEVICE) || exit 1; \
	done
	$(SGCLI) score graspnet $(GN) --split train --shots 1 --episodes $(EPISODES) $(PMF)
	$(SGCLI) train-heads graspnet $(GN) --segmentator sam --embedder pmf --preset $(HEADS_PRESET) --epochs $(HEADS_EPOCHS) --device $(DEVICE)
	for k in 1 5; do for s in similar novel; do \
	  $(SGCLI) score graspnet $(GN) --split $$s --shots $$k --episodes $(EPISODES) $(PMF) || exit 1; \
	done; done
	for s in similar novel; do \
	  $(SGCLI) evaluate graspnet $(GN) --split $$s --shots 1,5 --segmentator sam --embedder pmf --device $(DEVICE) \
	    --heads $(CACHE)/graspnet-kinect/sam+pmf/heads-$(HEADS_PRESET).pt || exit 1; \
	done

# Table III: OCID-grasp object-wise split, 1 shot (GSMR-CNN's same-image supports).
ocid: check-ocid $(STAMP)
	for s in object-train object; do \
	  $(PROPOSE) ocid $(OC) --split $$s $(SAM) --sam-checkpoint $(SAM_CKPT) --sam-model $(SAM_MODEL) --device $(DEVICE) || exit 1; \
	done
	$(SGCLI) score ocid $(OC) --split object-train --shots 1 --episodes $(EPISODES) $(PMF)
	$(SGCLI) train-heads ocid $(OC) --split object-train --segmentator sam --embedder pmf --preset $(HEADS_PRESET) --epochs $(HEADS_EPOCHS) --device $(DEVICE)
	$(SGCLI) score ocid $(OC) --split object --shots 1 $(PMF)
	$(SGCLI) evaluate ocid $(OC) --split object --shots 1 --segmentator sam --embedder pmf --device $(DEVICE) \
	  --heads $(CACHE)/ocid/sam+pmf/heads-$(HEADS_PRESET)-object-train.pt

paper: check-paper graspnet10i graspnet-grasp ocid

clean:
	rm -rf $(DEMO_DIR) .pytest_cache
