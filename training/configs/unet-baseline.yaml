# Plain four-level image-guided U-Net (training/modeling/unet.py), the comparison baseline.
# Same data, losses and sampling as the default model; a shorter run (20 min wall), like the ablation rows.
#   OMP_NUM_THREADS=1 celldepth-train train \
#     --data data/train --out runs/unet --config training/configs/unet-baseline.yaml
arch: unet
model_width: 8
batch_size: 8
crop: 256
lr: 0.002
weight_decay: 0.0001
schedule: cosine
epochs: 60
samples_per_epoch: 1024
time_budget_min: 20
val_fraction: 0.1
val_counts: [50, 300]
val_max_scenes: 24
num_workers: 1
threads: 1
seed: 0
