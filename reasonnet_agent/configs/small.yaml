# ~40 ms/frame streaming inference on 2 CPU cores (diagnostics/model_speed.py); too slow to train there.
feature_stride: 2
dim: 64
key_dim: 16
heads: 4
resnet_blocks: [1, 1, 1, 1]
resnet_width: 16
resnet_bottleneck: false
pillar_size: 0.5
pillar_channels: 32
bev_decoder_layers: 1
long_term_topk: 64
max_objects: 32
gat_layers: 1
occupancy_decoder_layers: 1
