# Stage 2 (temporal + global reasoning) of the `cpu` model: frozen stage-1 perception, its features cached
# once per frame; clips of 12 burn-in frames (tau x (T_s + T_l)) and 8 supervised frames.
# dos-train --config configs/train/cpu_stage2.yaml
model: cpu
init: runs/cpu_stage1/model.pt
data: data
out: runs/cpu_stage2
stage: 2
epochs: 8
warmup_epochs: 0.5
batch_size: 16
lr: 1.0e-3
lr_image_backbone: 5.0e-4
lr_reference_batch: 16
weight_decay: 0.07
grad_clip: 10.0
loss_frames: 8
cache_features: true
val_every: 8
checkpoint_every: 200
log_every: 20
workers: 1
threads: 2
seed: 0
