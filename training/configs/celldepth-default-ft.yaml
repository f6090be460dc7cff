# Superseded: stage 2 of the 1.1.0 model (kept to reproduce its card). 2.0.0 uses
# celldepth-default.yaml for both stages.
# Stage 2 of the bundled model service/models/celldepth-default.onnx: fine-tunes stage 1
# (training/configs/celldepth-default.yaml on the bright-field set, 58 min) on a varied set
# (bright field + phase contrast, confluence 0.2-1.0) with a frame rescale so that apparent
# cell size and contact density per pixel vary (0.55-1.4x), and stronger photometric jitter
# (gamma, noise, blur). Contacts only, as in stage 1.
# Launched on 2 CPU cores as two single-threaded DDP processes (batch 4 each = 8 per step):
#   celldepth-train simulate --out data/train-v2 --count 240 --seed 11 --modality mixed \
#     --confluence 0.2 1.0 --contacts 300 --strategy regions --workers 2
#   OMP_NUM_THREADS=1 torchrun --standalone --nproc_per_node 2 -m training.cli train \
#     --data data/train-v2 --out runs/default-ft --init runs/default/best.pt \
#     --config training/configs/celldepth-default-ft.yaml
arch: celldepth
model_width: 24
nspn_iterations: 6
batch_size: 4          # per process
crop: 256
lr: 0.0003
weight_decay: 0.0001
schedule: cosine       # decays by max(step, wall-time) progress
epochs: 60
samples_per_epoch: 1024
time_budget_min: 64
scale_range: [0.55, 1.4]
jitter_gamma: 0.35     # stronger photometric jitter than stage 1: other cameras and optics
jitter_noise: 0.03
jitter_blur: 1.5
count_max: 400
val_fraction: 0.1
val_counts: [50, 300]
val_max_scenes: 24
num_workers: 1
threads: 1
seed: 1
