# Approach 3: a UNET learns to segment the legs (stage 1), then its encoder, followed by two
# convolutional blocks, dropout 0.5 and GAP, classifies (stage 2) with its first 16 layers frozen
# (counted as the Keras UNET counts model.layers: the whole encoder, all 10 convolutions).
# Segmentation targets: leg masks made from depth (walkintent/masks; windows with a rejected,
# e.g. sunlit, frame are left out). `segmentation.masks: silhouette` uses the synthetic datasets'
# rendered silhouettes instead.
extends: base
approach: 3
name: approach3
model:
  name: unet_classifier
  weights: none
  options:
    base_width: 64
    depth: 4
    frozen_layers: 16   # Keras layers: 16 = the whole encoder, 7 = levels 1-2 (docs/fidelity.md)
    dropout: 0.5
segmentation:
  masks: depth          # or silhouette (synthetic data only)
  lr: 1.0e-4            # Adam
  batch_size: 16
  max_epochs: 30        # the paper shortened segmentation to 30 epochs
  options:
    base_width: 64
    depth: 4
presets:
  quick:
    data.image_size: 64
    data.batch_size: 32
    trainer.limit_train_batches: 150   # a fresh random 4800 windows each epoch
    trainer.max_epochs: 4
    optim.lr: 0.01
    model.options: {base_width: 16, depth: 4, frozen_layers: 16, dropout: 0.5}
    segmentation.options: {base_width: 16, depth: 4}
    segmentation.max_epochs: 2
    segmentation.batch_size: 32
    segmentation.lr: 1.0e-3
  paper: {}
