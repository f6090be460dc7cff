# The reproducible model's recipe (4.x; the 3.0.0 recipe is recipe-3.yaml): `celldepth-train recipe --out runs/NAME --seed S` (training/recipe.py)
# regenerates this training data with the simulator, writes each folder's split.json, trains
# with the step schedule below (no wall-time stop), exports NAME.onnx + NAME.pt and writes
# RUN/provenance.json. Every data seed is derived from S (celldepth.training.recipe.derived_seed), so
# (this file, S, the code) fixes the model up to floating-point non-determinism.
# `--scale smoke` runs the same code path on tiny data in seconds (tests/training/test_recipe.py).
#
# Held out of training, in one place: evaluation's "held-out family" test set is this family in
# this contrast mode (training/eval/testsets.py reads this key); no training part may use either.
held_out: {family: neuron, contrast: dic}

# simulate flags every training part shares: one pixel-size range and one tip (folders trained
# together must share the dataset's pixel size; the range's geometric mean is 0.293 µm/px, so
# scenes vary in scale by ±20 % around the model's nominal 20x grid)
simulate:
  contacts: 300
  pixel_size: [0.24, 0.3577]
  tip_diameter: 0.5
  width: 640
  height: 480
  confluence: [0.2, 1.0]
  val_fraction: 0.1

# the training mix: one dataset folder per part (names become PART:SCENE), 480 scenes
parts:
  - name: brightfield
    count: 240
    flags:
      family: [hela, fibroblast, epithelial, rounded]
      contrast: [brightfield]
      bit_depth: ["8", "12", "16"]
      contact_strategy: [regions, uniform, random]
      contact_model: [tip_max, tip_mean]
  - name: phase-hoffman
    count: 240
    flags:
      family: [hela, fibroblast, epithelial, rounded]
      contrast: [phase, hoffman]
      bit_depth: ["8", "12", "16"]
      contact_strategy: [regions, clusters, ellipse5]
      contact_model: [tip_max, point]

# TrainConfig fields (training/config.py); the run's --seed is S
train:
  arch: celldepth
  model_width: 24
  nspn_iterations: 6
  # per-image ridge calibration (training/modeling/ridge.py): 16 image features fitted to each
  # sample's input contacts in closed form, trained through its held-out loss
  calibration: 16
  calibration_scale: 4
  w_calib: 0.25
  batch_size: 8
  crop: 256
  lr: 0.002
  weight_decay: 0.0001
  schedule: cosine
  # one run on both cores; the step count and the patience rule are fixed before the run
  # (docs/training.md#the-reproducible-recipe): stop after 6 evaluation points (1500 steps)
  # without a better validation MAE on the dev split's held-out contacts
  steps: 5000
  warmup_steps: 150
  eval_every: 250
  patience: 6
  samples_per_epoch: 1024
  val_counts: [50, 300]
  val_max_scenes: 24
  val_seed: 0
  contact_model: tip_max
  pixel_size_um: 0.293
  # appearance randomization that keeps the geometry (celldepth.training.data.appearance)
  # and photometric jitter: other optics, cameras, focus and illumination than the renderer's
  jitter_gain: 0.2
  jitter_gamma: 0.3
  jitter_noise: 0.02
  jitter_invert: 0.5
  jitter_blur: 1.5
  jitter_tone: 0.5
  jitter_relief: 0.3
  jitter_bandpass: 0.3
  jitter_illum: 0.5
  num_workers: 1
  threads: 2
  # the σ head (per-pixel Laplace scale, docs/uncertainty.md), trained with the depth
  uncertainty: true
  w_uncertainty: 0.1

export:
  name: celldepth-recipe
  version: 4.0.0
  tta: none
  bench: true

# --scale smoke: the same path on tiny data (values replace those above)
smoke:
  simulate: {width: 160, height: 128, contacts: 80}
  count: 3
  train:
    model_width: 4
    nspn_iterations: 2
    batch_size: 2
    crop: 64
    steps: 3
    warmup_steps: 1
    eval_every: 2
    patience: null
    calibration: 4
    samples_per_epoch: 4
    val_counts: [20]
    val_max_scenes: 2
    num_workers: 0
  export: {bench: false}
