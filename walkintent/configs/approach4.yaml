# Approach 4 (beyond the paper): a per-window encoder (any registered backbone) and a causal
# temporal head trained on clips of whole trials, transitions included, with a loss at every
# window. No look-ahead: the head sees only the current and past windows, so streaming costs one
# encoder pass and one head update per new frame. See docs/training.md, "Approach 4".
extends: base
approach: 4
name: approach4
data:
  input_form: dif
  crop: false
  batch_size: 4           # clips per batch (each temporal.clip_len windows)
model:
  name: resnet18_ca
  weights: none
  options:
    reduction: 16
temporal:
  head: tcn               # tcn (causal dilated convolution) or gru (carries its state)
  hidden: 128
  layers: 3               # tcn: dilations 1, 2, 4 (receptive field 15 windows = 1 s)
  kernel: 3
  dropout: 0.1
  clip_len: 40            # windows per training clip (2.7 s at 15 Hz)
  clip_stride: 8
  eval_clip_len: 96
  warmup: null            # null: the head's receptive field - 1 (tcn), 8 (gru)
  tbptt_steps: 8          # gru only
  label_source: joy_snapped   # joy_snapped, vel, later, onsets (synthetic only)
  anticipation_s: 0.0     # > 0: train to announce the class this many seconds ahead
  balanced: true          # class-balanced clip sampling
  loss: ce                # ce or anticipation
  anticipation_ramp_s: 0.64
  init_from: null         # an approach 1/2 run folder (its best checkpoint) for the encoder
online:
  rule: filter
presets:
  quick:                  # a 2-core CPU: fine-tune an approach-2 quick run's encoder
    data.image_size: 64   # (--set temporal.init_from=runs/approach2; see docs/training.md)
    temporal.layers: 2    # receptive field 7 windows (0.47 s), warm-up 6 of 24 per clip
    temporal.clip_len: 24
    trainer.limit_train_batches: 120   # 120 batches of 4 clips x 24 windows per epoch
    trainer.limit_val_batches: 40
    trainer.max_epochs: 2
    optim.lr: 0.005
  paper:
    model.weights: imagenet
