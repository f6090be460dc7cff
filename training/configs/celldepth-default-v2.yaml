# Training config of the bundled model service/models/celldepth-default.onnx (2.x).
# One process, batch 8, on 2 CPU cores (one for the network, one for the data worker): on
# this machine a single process trained a better model in 20 min than two DDP processes with
# batch 4 each in 58 (dense MAE on a development set 0.220 vs 0.278 µm at 300 contacts; see
# reports/ablation/NOTES.md). Contacts only. Data: the bright-field set and the varied set
# (bright field + phase contrast, confluence 0.2-1.0) read as one, with a 0.55-1.4x frame
# rescale (apparent cell size and contact density per pixel vary) and photometric jitter
# for other cameras and optics:
#   celldepth-train simulate --out data/train --count 240 --seed 1 --contacts 300 --strategy regions
#   celldepth-train simulate --out data/train-v2 --count 240 --seed 11 --modality mixed \
#     --confluence 0.2 1.0 --contacts 300 --strategy regions
#   OMP_NUM_THREADS=1 celldepth-train train --data data/train data/train-v2 --out runs/default-v2 \
#     --config training/configs/celldepth-default-v2.yaml
arch: celldepth
model_width: 24
nspn_iterations: 6
batch_size: 8
crop: 256
lr: 0.002
weight_decay: 0.0001
schedule: cosine       # decays by max(step, wall-time) progress
epochs: 200
samples_per_epoch: 1024
time_budget_min: 72
scale_range: [0.55, 1.4]
jitter_gamma: 0.35
jitter_noise: 0.03
jitter_blur: 1.5
count_max: 400
val_fraction: 0.1
val_counts: [50, 300]
val_max_scenes: 24
num_workers: 1
threads: 1
seed: 2
