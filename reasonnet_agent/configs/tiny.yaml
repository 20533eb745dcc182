# Unit tests: a 10 x 10 feature grid and a memory that fills after 3 frames.
feature_stride: 5
dim: 32
key_dim: 8
heads: 2
ffn_mult: 2
dropout: 0.0
resnet_blocks: [1, 1, 1, 1]
resnet_width: 8
resnet_bottleneck: false
pillar_size: 1.25
pillar_channels: 16
bev_decoder_layers: 1
short_term_frames: 2
long_term_frames: 1
memory_every: 1
long_term_topk: 10
max_objects: 8
env_pool: 2
gat_layers: 1
gat_heads: 2
occupancy_decoder_layers: 1
