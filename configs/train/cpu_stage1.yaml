# Stage 1 (perception) of the `cpu` model on a 2-core CPU, with small camera images and a lighter LiDAR.
# The demonstrator is `tracking+social`, not the privileged expert: every one of its decisions has a cause in
# what the sensors saw. It sees through this file's rig (--sensors-from: the rig's sensors, all off, so that
# only their visibility flags are cast), so that what it reacts to is in the model's inputs, and each episode
# comes with its counterfactual twin (--twins), so that frames alike before an occlusion carry different actions
# after it:
# dos-collect --scenarios all --episodes 30 --twins --workers 2 --out data/ --expert experts.baselines:TrackingSocialAgent --sensors-from configs/train/cpu_stage1.yaml
# dos-collect --scenarios all --episodes 0 --cases train --case-repeats 3 --twins --workers 2 --out data/ --expert experts.baselines:TrackingSocialAgent --sensors-from configs/train/cpu_stage1.yaml
# dos-train --config configs/train/cpu_stage1.yaml
model: cpu
# Perception that sees pedestrians and motion (each a departure: reasonnet_agent/README.md). PointPillars also
# pillarises the sweep 0.5 s before on a canvas of its own (a single sweep shows where a truck is, not that it
# brakes), the speed channel weighs 5 box channels in the BEV loss, an 8-channel detail map on the 1 m BEV grid
# lets a 0.5 m pedestrian be found inside a 5 m feature cell, and pedestrian centres weigh 3 in the focal loss.
model_overrides: {lidar_past_frames: 5, bev_speed_weight: 5, lidar_detail_channels: 8, bev_pedestrian_weight: 3}
sensors:
  front: {width: 128, height: 128}
  left: {width: 64, height: 64}
  right: {width: 64, height: 64}
  rear: {width: 64, height: 64}
  # 40 deg, not the paper's ~22 deg crop: at DOS's stop lines the ego's light stands 16.3 deg off its heading
  # (the far right corner of the box, 22-23 m ahead), outside a 30 deg view. 176 x 128 pixels (0.23 deg each, as
  # the default rig's 128 px at 30 deg) resolve #1's pedestrian over the parked cars: the occlusion report with this
  # rig sees it earlier in 100 % of the cases (#3's car too), against 0 % with 64 x 64 (docs/experiments.md)
  focus: {width: 176, height: 128, fov: 40}
  lidar: {points: 4096, channels: 16, azimuth_steps: 360}
data: data
out: runs/cpu_stage1
stage: 1
epochs: 2
warmup_epochs: 0.25
batch_size: 32
# The paper scales lr by batch/512 for 35 epochs over ~2M frames; a CPU run sees ~100x fewer steps, so the
# same rule is applied relative to a batch of 32.
lr: 1.0e-3
lr_image_backbone: 5.0e-4
lr_reference_batch: 32
weight_decay: 0.07
grad_clip: 10.0
frame_stride: 3
augment: true
# at rest the demonstrator's data say "red" 9 times in 10 (it leaves as soon as the light is green): as many green
# frames at rest as red ones, so that the light head must read the lamp, not the speed
balance_lights_at_rest: true
val_every: 8
checkpoint_every: 200
log_every: 20
workers: 1
threads: 2
seed: 0
