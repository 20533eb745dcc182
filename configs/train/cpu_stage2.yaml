# Stage 2 (temporal + global reasoning) of the `cpu` model: frozen stage-1 perception, its features cached
# once per frame; clips of 80 burn-in frames (tau x (T_s + T_l), the memory's span) and 20 supervised frames,
# starting up to a burn-in before their episode.
# torchrun --standalone --nproc_per_node 2 -m reasonnet_agent.train --config configs/train/cpu_stage2.yaml
# (dos-train --config ... gives the same losses in one process; on 2 cores, 2 torch threads beside the loader
# worker oversubscribe them)
model: cpu
# Occupancy targets are sparse (~2 % of cells, far fewer for occluded actors): with the paper's BCE the
# decoder settles below p = 0.5 everywhere in a CPU-sized run; the focal variant weighs the positives.
# The cells of actors hidden from the sensors weigh 10 times another in the occupancy loss: they are a few cells in
# 2,500, and finding them is what the memory and the graph are for (the shipped model before this reached an AP
# of 0.025 on them).
# Stage 1's waypoint GRU is kept (reasonnet_agent/config.py, stage2_trains_waypoint_decoder), and the memory readout
# is placed by the ego pose (memory_alignment_sigma); the shipped stage 1 was trained before either field existed,
# so its checkpoint says the defaults (a stage-2 run takes its init checkpoint's model config).
model_overrides: {occupancy_loss: focal, occupancy_hidden_weight: 10, stage2_trains_waypoint_decoder: false,
                  memory_alignment_sigma: 2.5}
init: runs/cpu_stage1/model.pt
data: data
out: runs/cpu_stage2
stage: 2
epochs: 4
warmup_epochs: 0.3
batch_size: 16
lr: 1.0e-3
lr_image_backbone: 5.0e-4
lr_reference_batch: 16
weight_decay: 0.07
grad_clip: 10.0
loss_frames: 20
cache_features: true
val_every: 8
checkpoint_every: 200
log_every: 20
workers: 1
threads: 1
seed: 0
