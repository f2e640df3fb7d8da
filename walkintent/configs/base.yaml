# Settings shared by every approach (the paper's training recipe). Each approach's YAML starts
# with `extends: base` and overrides what differs. Any key can be overridden from the command
# line: walkintent fit --approach 2 --set trainer.max_epochs=30 --set data.batch_size=32
seed: 0
split:            # participant ids; all null = the paper's split (train 1-14 minus 5, 8, 11)
  train: null
  val: null
  test: null
data:
  input_form: dif       # dif (last - first of 4 frames) or add (sum of the 4)
  crop: false           # crop to the dataset's ROI before resizing
  image_size: 224       # model resolution (resize preserving aspect, centred padding)
  batch_size: 64
  num_workers: 2
  augment: true         # brightness/contrast, shift, zoom, Gaussian blur (no rotation or flip)
  cache_dir: null       # prepared-frame cache; null = $WALKINTENT_HOME/prepared
  timestamp_tolerance_s: null  # format-1.1 trials: nearest frame to a 1/15 s tick within this; null = one camera period
  bridge_ticks: 2              # format-1.1 trials: gaps of up to 2 ticks are filled with the nearest frames; longer ones split
  allow_missing_classes: false # true: train even when a split has no sequence of a class (else an error)
optim:                  # SGD with Nesterov momentum; LR halves on a 4-epoch train-loss plateau
  lr: 1.0e-3
  momentum: 0.9
  nesterov: true
  weight_decay: 0.0
  lr_factor: 0.5
  lr_patience: 4
  min_lr: 1.0e-4
trainer:                # passed to lightning.Trainer
  max_epochs: 100
  accelerator: auto
  devices: auto
  num_nodes: 1
  strategy: auto
  precision: 32-true
  deterministic: true
  log_every_n_steps: 10
  limit_train_batches: null  # null = all; a float is a fraction of the batches, an int a count
  limit_val_batches: null
callbacks:
  precise_bn_batches: 20   # re-estimate BatchNorm statistics on 20 train batches before each
                           # validation (0 = off); see walkintent/callbacks/precise_bn.py
focus:                   # Grad-CAM focus vs the person's masks (walkintent focus, and during fit)
  masks: depth           # mask source: depth (works on any recording) or silhouette (synthetic)
  threshold: 0.5         # heatmap binarisation threshold (of its per-image max)
  every_n_epochs: 0      # > 0: log val/focus_dice and val/focus_iou every N epochs (--focus-every)
  max_batches: 10        # validation batches per focus evaluation during fit (null = all)
export:
  formats: [torchscript, export, onnx]   # onnx only when the onnx extra is installed
online:                  # the decision rule of simulate-trials and stream (--rule wins)
  rule: paper            # paper (the paper's post-processing), filter or none (the raw argmax)
  min_duration_s: 2.0    # paper: a new action is accepted only after the last lasted this long
  forbidden: null        # paper: impossible direct changes (null: turn right <-> turn left)
  filter:                # the probabilistic online filter (walkintent/online/filter.py)
    dwell_s: 2.0         # expected time in one action, s (duration prior; no hard lock)
    rate_hz: 15.0        # the decision rate, Hz (the contract's)
    emission_floor: 0.1  # uniform weight mixed into each window's probabilities
    class_prior: null    # the training set's class prior (null: uniform, the balanced set)
    switch_threshold: 0.0  # hysteresis: posterior a new class needs (0 = plain argmax), [0, 1)
    forbidden: null      # impossible direct changes (null: turn right <-> turn left)
    num_classes: 4
