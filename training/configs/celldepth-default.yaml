# Training config of the bundled model's network (service/models/celldepth-default.onnx 2.2.0 =
# the 2.1.0 network retagged with tta d4), all stages.
# One process, batch 8, on 2 CPU cores (one intra-op thread for the network, one data worker);
# two DDP processes with batch 4 each trained clearly worse models here (reports/ablation/NOTES.md).
#   stage 1: OMP_NUM_THREADS=1 celldepth-train train --data data/train --out runs/full-1p \
#              --config training/configs/celldepth-default.yaml --time-budget-min 20
#   stage 2: OMP_NUM_THREADS=1 celldepth-train train --data data/train data/train-v2 \
#              --out runs/ft-union --init runs/full-1p/best.pt \
#              --config training/configs/celldepth-default.yaml --lr 0.0005 --time-budget-min 18 --seed 3
#   stage 3: OMP_NUM_THREADS=1 celldepth-train train --data data/train data/train-v2 \
#              --out runs/ft3 --init runs/ft-union/best.pt \
#              --config training/configs/celldepth-default.yaml --lr 0.00025 --time-budget-min 24 --seed 3
# (data: celldepth-train simulate --out data/train --count 240 --seed 1 --contacts 300 and
#  celldepth-train simulate --out data/train-v2 --count 240 --seed 11 --modality mixed
#  --confluence 0.2 1.0 --contacts 300; the 2.0.0 runs passed --batch-size 8, the default here;
#  a 56-min stage 1 followed by stage 2 made a worse model, see the model card)
# then: export --residual-correction '{"ring_inner_px": 3, "ring_outer_px": 5, "sigma_px": 32,
#  "clip_um": 0.3}' --version 2.1.0, and celldepth-train retag … --version 2.2.0 --tta d4
# Those stages were cut by wall time, so their step counts are not reproducible; with this file
# a run makes `steps` steps (the schedule counts steps; --time-budget-min is only a safety cap).
# The reproducible model is training/configs/recipe.yaml (`celldepth-train recipe`).
arch: celldepth
model_width: 24
nspn_iterations: 6
batch_size: 8          # per process
crop: 256
lr: 0.002
weight_decay: 0.0001
schedule: cosine       # over steps
steps: 1500            # about 20 min on 2 CPU cores (docs/training.md)
warmup_steps: 50
eval_every: 128        # one epoch of 1024 samples
samples_per_epoch: 1024
val_fraction: 0.1
val_counts: [50, 300]
val_max_scenes: 24
num_workers: 1
threads: 1
seed: 0
