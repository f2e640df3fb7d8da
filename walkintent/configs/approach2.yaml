# Approach 2: ResNet-50 with a channel-wise attention block after its last stage (avg pool ->
# 1x1 conv -> ReLU -> 1x1 conv -> sigmoid, reduction 16). The paper's best model: cropped ADD.
extends: base
approach: 2
name: approach2
data:
  input_form: add
  crop: true
model:
  name: resnet50_ca
  weights: none
  options:
    reduction: 16
presets:
  quick:                # a 2-core CPU in minutes (measured: see docs/training.md)
    model.name: resnet18_ca   # ResNet-50 trains ~2.5x slower per image on CPU
    data.input_form: dif  # at 64 px from scratch ADD+crop learns far slower than DIF
    data.crop: false
    data.image_size: 64
    data.batch_size: 32
    trainer.limit_train_batches: 150   # a fresh random 4800 windows each epoch
    trainer.max_epochs: 4
    optim.lr: 0.01
  paper:
    model.weights: imagenet
