# Approach 1: single-frame classification with a classic CNN (the paper: VGG16-BN with a tanh
# last activation, or ResNet-50). ResNet-50 on uncropped DIF was the paper's best approach-1 cell.
# Choose VGG with --model vgg16_bn.
extends: base
approach: 1
name: approach1
model:
  name: resnet50
  weights: none         # none | imagenet (from torchvision's local cache) | path to a state dict
  options: {}
presets:
  quick:                # a 2-core CPU in minutes (measured: see docs/training.md)
    model.name: resnet18   # ResNet-50 trains ~2.5x slower per image on CPU
    data.input_form: dif  # at 64 px from scratch ADD+crop learns far slower than DIF
    data.crop: false
    data.image_size: 64
    data.batch_size: 32
    trainer.limit_train_batches: 150   # a fresh random 4800 windows each epoch
    trainer.max_epochs: 4
    optim.lr: 0.01
  paper:                # the paper's settings (ImageNet weights must be in torchvision's cache)
    model.weights: imagenet
