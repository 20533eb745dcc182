# Trains both stages on a 2-core CPU (configs/train/cpu_stage*.yaml, with small camera images).
# The paper's memory (T_s = 4, T_l = 2, tau = 2) on a 10 x 10 grid of 5 m feature cells.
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
