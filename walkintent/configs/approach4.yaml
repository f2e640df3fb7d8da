# Approach 4 (beyond the paper): a causal temporal head trained on clips of whole trials,
# transitions included, with a loss at every window, over either the leg kinematics of each
# 15 Hz tick (temporal.inputs: kinematics, the default: no CNN) or a per-window encoder (any
# registered backbone; temporal.inputs: frames). No look-ahead: the head sees only the current
# and past windows, so streaming costs one head update (and one encoder pass) per new frame.
# See docs/training.md, "Approach 4".
extends: base
approach: 4
name: approach4
data:
  input_form: dif
  crop: false
  batch_size: 32          # clips per batch (each temporal.clip_len windows)
model:
  name: resnet18_ca
  weights: none
  options:
    reduction: 16
temporal:
  inputs: kinematics      # kinematics: leg kinematics per tick, no CNN (docs/training.md);
                          # frames: the window encoder (model.*) and the head
  kinematics: depth       # the stream: depth (measured, as a real walker) or truth (synthetic)
  odometry: false         # add the walker's wheel speed and yaw rate (the paper's confound)
  min_valid: 0.5          # a tick with less than half its features measured (a depth outage in
                          # sunlight) answers "no measurement", so the rule keeps its decision
                          # (docs/training.md: 0.35 -> 0.17 false switches on three validation folds)
  head: tcn               # tcn (causal dilated convolution) or gru (carries its state)
  hidden: 64
  layers: 6               # tcn: dilations 1, 2, ..., 32 (receptive field 127 windows = 8.5 s:
                          # back to the turn, so a slowdown after it reads as the stop;
                          # docs/training.md: 95.8 -> 97.2 % on three validation folds)
  kernel: 3
  dropout: 0.1
  clip_len: 192           # windows per training clip (12.8 s at 15 Hz; the first 126 warm up)
  clip_stride: 8
  eval_clip_len: 256
  warmup: null            # null: the head's receptive field - 1 (tcn), 8 (gru)
  tbptt_steps: 8          # gru only
  label_source: joy_snapped   # joy_snapped, vel, later, onsets (synthetic only)
  anticipation_s: 0.0     # > 0: train to announce the class this many seconds ahead
  balanced: true          # class-balanced clip sampling
  loss: anticipation      # ce or anticipation
  anticipation_ramp_s: 0.64
  forgive: previous       # anticipation loss: the ramp forgives only the previous action (a
                          # wrong turn direction at an onset costs from the first window), or
                          # all wrong classes (docs/training.md: 0.12 -> 0.10 false switches)
  swap_weight: 0.0        # > 0: a turn's windows given to the opposite turn cost this much more
  mirror: 0.0             # kinematics: the share of training clips given as their left/right
                          # mirror, turns swapped (docs/training.md: no gain on six folds)
  init_from: null         # frames: an approach 1/2 run folder (its best checkpoint) for the encoder
online:
  rule: filter            # kinematics too: ahead of the paper rule on three validation folds
                          # (docs/training.md: 95.8 against 88.5 % within 0.64 s)
  filter:                 # on six validation folds, 0.10 -> 0.03 false switches per trial with
    dwell_s: 3.0          # the same coverage and none missed (docs/training.md)
    switch_threshold: 0.5 # hysteresis: a change needs half of the posterior
presets:
  quick:                  # a 2-core CPU: the kinematics-only decoder, trained from scratch
    data.batch_size: 32   # clips per batch
    data.image_size: 64
    trainer.limit_train_batches: 60
    trainer.limit_val_batches: null
    trainer.max_epochs: 18   # 6 left the braking step to a turn class (docs/training.md)
    trainer.gradient_clip_val: 1.0
    optim.lr: 0.01
  quick-frames:           # a 2-core CPU: fine-tune an approach-2 quick run's encoder
    temporal.inputs: frames   # (--set temporal.init_from=runs/approach2; see docs/training.md)
    data.batch_size: 4
    data.image_size: 64
    temporal.hidden: 128
    temporal.layers: 2    # receptive field 7 windows (0.47 s), warm-up 6 of 24 per clip
    temporal.clip_len: 24
    temporal.eval_clip_len: 96
    temporal.loss: ce
    online.rule: filter
    online.filter.dwell_s: 2.0          # the filter's defaults: the kinematic ones above were
    online.filter.switch_threshold: 0.0 # chosen for the kinematic decoder
    trainer.limit_train_batches: 120   # 120 batches of 4 clips x 24 windows per epoch
    trainer.limit_val_batches: 40
    trainer.max_epochs: 2
    optim.lr: 0.005
  paper:                  # the window encoder on a GPU (the former defaults)
    temporal.inputs: frames
    model.weights: imagenet
    data.batch_size: 4
    temporal.hidden: 128
    temporal.layers: 3
    temporal.clip_len: 40
    temporal.eval_clip_len: 96
    temporal.loss: ce
    online.rule: filter
    online.filter.dwell_s: 2.0          # the filter's defaults: the kinematic ones above were
    online.filter.switch_threshold: 0.0 # chosen for the kinematic decoder
