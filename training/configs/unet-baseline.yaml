# Plain four-level image-guided U-Net (training/modeling/unet.py), the comparison baseline.
# Same data, losses, sampling and number of steps as the default model (celldepth-default.yaml).
#   OMP_NUM_THREADS=1 celldepth-train train \
#     --data data/train --out runs/unet --config training/configs/unet-baseline.yaml
arch: unet
model_width: 8
batch_size: 8
crop: 256
lr: 0.002
weight_decay: 0.0001
schedule: cosine
steps: 1500
warmup_steps: 50
eval_every: 128
samples_per_epoch: 1024
val_fraction: 0.1
val_counts: [50, 300]
val_max_scenes: 24
num_workers: 1
threads: 1
seed: 0
