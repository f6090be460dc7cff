# Fine-tune experiment (not shipped): no smoothness term, 13 min from runs/default/best.pt (--init).
arch: celldepth
model_width: 24
nspn_iterations: 6
batch_size: 4
crop: 256
lr: 0.0005
weight_decay: 0.0001
schedule: cosine
warmup_fraction: 0.0
epochs: 60
samples_per_epoch: 1024
time_budget_min: 13
val_fraction: 0.1
val_counts: [50, 300]
val_max_scenes: 24
num_workers: 1
threads: 1
seed: 0
w_smooth: 0.0
