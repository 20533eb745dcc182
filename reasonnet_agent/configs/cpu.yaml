# Trains both stages on a 2-core CPU (configs/train/cpu_stage*.yaml, with small camera images).
# A memory that spans DOS's occlusions (a departure from the paper's T_s = 4, T_l = 2, tau = 2, which span
# 1.2 s at 10 Hz): #3's oncoming car stays hidden 5-8 s between being seen and entering the path. Written every
# tau = 5 frames (0.5 s), 8 short-term and 8 long-term frames hold evidence from 8 s back at least (longer once
# the long-term buffer packs the selected cells of several evicted frames into one), on a 10 x 10 grid of 5 m
# feature cells. tau is not 10: #1's pedestrian is seen inside the grid for only 5-11 frames before the van hides
# it, so a write every 10 frames missed it in about half the cases. The plan reads the reasoning
# (plan_reads_reasoning, a departure) through stage 1's waypoint GRU, which stage 2 keeps
# (stage2_trains_waypoint_decoder: false). The readout weighs memory cells by where they were written (sigma half a
# feature cell, a departure, model/temporal.py): by content alone the shipped model held no more of #1's hidden
# pedestrian than of the empty spot in its twin.
short_term_frames: 8
long_term_frames: 8
memory_every: 5
memory_alignment_sigma: 2.5
plan_reads_reasoning: true
stage2_trains_waypoint_decoder: false
feature_stride: 5
dim: 48
key_dim: 16
heads: 4
ffn_mult: 2
dropout: 0.0
resnet_blocks: [1, 1, 1, 1]
resnet_width: 16
resnet_bottleneck: false
pillar_size: 1.25
pillar_channels: 24
bev_decoder_layers: 1
long_term_topk: 25
max_objects: 16
env_pool: 2
gat_layers: 1
gat_heads: 4
occupancy_decoder_layers: 1
