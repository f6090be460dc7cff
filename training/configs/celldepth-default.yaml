# Training config of the bundled model service/models/celldepth-default.onnx.
# Launched on 2 CPU cores as two single-threaded DDP processes (batch 4 each = 8 per step):
#   OMP_NUM_THREADS=1 torchrun --standalone --nproc_per_node 2 -m training.cli train \
#     --data /work/data/train --out runs/default --config training/configs/celldepth-default.yaml
arch: celldepth
model_width: 24
nspn_iterations: 6
batch_size: 4          # per process
crop: 256
lr: 0.002
weight_decay: 0.0001
schedule: cosine       # decays by max(step, wall-time) progress
epochs: 60
samples_per_epoch: 1024
time_budget_min: 58
val_fraction: 0.1
val_counts: [50, 300]
val_max_scenes: 24
num_workers: 1
threads: 1
seed: 0
