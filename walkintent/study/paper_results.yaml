# The paper's published figures, transcribed from its LaTeX tables (and the sentences that give
# numbers without a table), so that `walkintent study` can put each beside the project's value.
#
# Percentages as the paper prints them (97.02 means 97.02 %), losses as printed, training times
# in hours, delays in seconds. Every number is written with a decimal point (PyYAML reads 1e-3
# without one as a string); walkintent/study/paper.py checks every field's type when it loads.
# Cells are named as the `paper` preset's grid names them (walkintent/study/grid.py).

source: >-
  Human motion decoding from lower-body RGB-D video of a smart walker (the paper whose LaTeX
  source the project follows); table numbers as in its Results section and appendix.

# Tables "Validation results of the VGG16 and ResNet-50 ..." (approaches 1 and 2) and
# "Validation results of the adapted UNET classification model ..." (approach 3, with its loss).
# P >= ACC >= R in every row and F1 close to 2PR/(P+R) of these P and R (up to 0.06 off, more
# than rounding: probably averaged over batches): Keras' default thresholded micro
# Precision()/Recall(), not macro averages (issue 13).
validation:
  a1-vgg16_bn-dif-nocrop: {acc: 97.02, f1: 96.80, precision: 97.38, recall: 96.23, train_time_h: 4.45}
  a1-vgg16_bn-dif-crop: {acc: 94.76, f1: 95.02, precision: 95.66, recall: 94.37, train_time_h: 4.47}
  a1-vgg16_bn-add-nocrop: {acc: 95.50, f1: 96.28, precision: 97.79, recall: 94.82, train_time_h: 4.44}
  a1-vgg16_bn-add-crop: {acc: 94.48, f1: 94.53, precision: 94.99, recall: 94.03, train_time_h: 4.54}
  a1-resnet50-dif-nocrop: {acc: 98.42, f1: 98.27, precision: 98.52, recall: 98.03, train_time_h: 4.45}
  a1-resnet50-dif-crop: {acc: 94.37, f1: 94.34, precision: 95.24, recall: 93.47, train_time_h: 4.47}
  a1-resnet50-add-nocrop: {acc: 96.34, f1: 96.26, precision: 96.65, recall: 95.83, train_time_h: 4.44}
  a1-resnet50-add-crop: {acc: 94.87, f1: 95.76, precision: 97.05, recall: 94.48, train_time_h: 4.46}
  a2-resnet50_ca-dif-nocrop: {acc: 99.04, f1: 99.03, precision: 99.04, recall: 99.04, train_time_h: 2.93}
  a2-resnet50_ca-dif-crop: {acc: 98.31, f1: 98.32, precision: 98.37, recall: 98.25, train_time_h: 2.76}
  a2-resnet50_ca-add-nocrop: {acc: 99.38, f1: 99.39, precision: 99.38, recall: 99.38, train_time_h: 3.86}
  a2-resnet50_ca-add-crop: {acc: 99.61, f1: 99.61, precision: 99.61, recall: 99.61, train_time_h: 4.17}
  a3-unet_classifier-dif-nocrop: {acc: 94.09, loss: 0.16, f1: 94.14, precision: 94.29, recall: 93.92, train_time_h: 4.48}
  a3-unet_classifier-dif-crop: {acc: 93.47, loss: 0.17, f1: 93.36, precision: 93.70, recall: 93.02, train_time_h: 4.53}
  a3-unet_classifier-add-nocrop: {acc: 90.82, loss: 0.24, f1: 91.08, precision: 92.07, recall: 90.23, train_time_h: 4.49}
  a3-unet_classifier-add-crop: {acc: 92.79, loss: 0.27, f1: 92.69, precision: 93.08, recall: 92.34, train_time_h: 4.43}

# Tables "Quantative evaluation results ... for validation grad-CAMs" (approaches 1 and 2) and
# "Quantitative focus evaluation results ... of the validation grad-CAMs ... adapted UNET".
focus_val:
  a1-vgg16_bn-dif-nocrop: {dice: 16.16, dice_std: 9.64, iou: 9.10, iou_std: 5.87}
  a1-vgg16_bn-dif-crop: {dice: 22.57, dice_std: 14.26, iou: 13.44, iou_std: 8.95}
  a1-vgg16_bn-add-nocrop: {dice: 20.19, dice_std: 6.84, iou: 11.39, iou_std: 4.21}
  a1-vgg16_bn-add-crop: {dice: 28.34, dice_std: 9.17, iou: 16.84, iou_std: 6.26}
  a1-resnet50-dif-nocrop: {dice: 29.06, dice_std: 13.26, iou: 17.70, iou_std: 9.01}
  a1-resnet50-dif-crop: {dice: 32.09, dice_std: 11.57, iou: 19.67, iou_std: 8.22}
  a1-resnet50-add-nocrop: {dice: 22.10, dice_std: 16.00, iou: 13.36, iou_std: 10.51}
  a1-resnet50-add-crop: {dice: 32.13, dice_std: 13.34, iou: 19.89, iou_std: 9.48}
  a2-resnet50_ca-dif-nocrop: {dice: 30.37, dice_std: 12.86, iou: 18.59, iou_std: 9.13}
  a2-resnet50_ca-dif-crop: {dice: 32.90, dice_std: 9.13, iou: 20.04, iou_std: 6.43}
  a2-resnet50_ca-add-nocrop: {dice: 26.30, dice_std: 14.71, iou: 15.99, iou_std: 10.04}
  a2-resnet50_ca-add-crop: {dice: 31.79, dice_std: 8.54, iou: 19.21, iou_std: 6.13}
  a3-unet_classifier-dif-nocrop: {dice: 19.48, dice_std: 8.00, iou: 11.01, iou_std: 5.06}
  a3-unet_classifier-dif-crop: {dice: 18.27, dice_std: 10.46, iou: 10.44, iou_std: 6.80}
  a3-unet_classifier-add-nocrop: {dice: 21.21, dice_std: 7.80, iou: 12.08, iou_std: 4.88}
  a3-unet_classifier-add-crop: {dice: 28.17, dice_std: 9.66, iou: 16.75, iou_std: 6.35}

# Appendix table "Quantative evaluation results ... for test grad-CAMs" (approaches 1 and 2; its
# approach-2 rows are also the table "... of the test grad-CAMs ... ResNet-50 ... attention").
# The paper gives no test focus for approach 3.
focus_test:
  a1-vgg16_bn-dif-nocrop: {dice: 17.18, dice_std: 8.60, iou: 9.64, iou_std: 5.31}
  a1-vgg16_bn-dif-crop: {dice: 26.39, dice_std: 13.64, iou: 15.91, iou_std: 9.12}
  a1-vgg16_bn-add-nocrop: {dice: 20.99, dice_std: 7.75, iou: 11.94, iou_std: 4.91}
  a1-vgg16_bn-add-crop: {dice: 28.62, dice_std: 10.90, iou: 17.18, iou_std: 7.64}
  a1-resnet50-dif-nocrop: {dice: 26.01, dice_std: 15.19, iou: 15.84, iou_std: 10.24}
  a1-resnet50-dif-crop: {dice: 28.38, dice_std: 13.05, iou: 17.21, iou_std: 8.92}
  a1-resnet50-add-nocrop: {dice: 16.93, dice_std: 14.07, iou: 9.95, iou_std: 9.19}
  a1-resnet50-add-crop: {dice: 29.37, dice_std: 12.54, iou: 17.86, iou_std: 8.87}
  a2-resnet50_ca-dif-nocrop: {dice: 29.97, dice_std: 14.56, iou: 18.50, iou_std: 10.26}
  a2-resnet50_ca-dif-crop: {dice: 32.38, dice_std: 10.32, iou: 19.76, iou_std: 7.20}
  a2-resnet50_ca-add-nocrop: {dice: 22.14, dice_std: 13.02, iou: 13.07, iou_std: 8.59}
  a2-resnet50_ca-add-crop: {dice: 32.30, dice_std: 8.83, iou: 19.60, iou_std: 6.37}

# Table "Validation results, in percentage, of the UNET model, as well as the training time for
# 30 epochs" (approach 3, stage 1: accuracy = pixel accuracy, loss = the binary cross-entropy).
segmentation_val:
  a3-unet_classifier-dif-nocrop: {accuracy: 98.80, loss: 0.02, iou: 93.81, iou_std: 1.96, dice: 96.80, dice_std: 1.05, train_time_h: 1.37}
  a3-unet_classifier-dif-crop: {accuracy: 98.36, loss: 0.03, iou: 93.85, iou_std: 1.95, dice: 96.81, dice_std: 1.05, train_time_h: 1.37}
  a3-unet_classifier-add-nocrop: {accuracy: 98.94, loss: 0.02, iou: 94.34, iou_std: 1.71, dice: 97.08, dice_std: 0.91, train_time_h: 1.38}
  a3-unet_classifier-add-crop: {accuracy: 98.57, loss: 0.03, iou: 94.52, iou_std: 1.71, dice: 97.17, dice_std: 0.91, train_time_h: 1.37}

# Appendix table "Evaluation results ... of the UNET model segmentation over the test set".
segmentation_test:
  a3-unet_classifier-dif-nocrop: {iou: 90.79, iou_std: 5.55, dice: 95.08, dice_std: 3.27}
  a3-unet_classifier-dif-crop: {iou: 91.89, iou_std: 4.66, dice: 95.71, dice_std: 2.64}
  a3-unet_classifier-add-nocrop: {iou: 92.12, iou_std: 5.71, dice: 95.80, dice_std: 3.45}
  a3-unet_classifier-add-crop: {iou: 93.63, iou_std: 3.41, dice: 96.68, dice_std: 1.87}

# Table "Percentage of wrongly classified frames in the test set, by the ResNet-50 model with an
# attention mechanism" (the paper reports it for approach 2 only).
test_wrong:
  a2-resnet50_ca-dif-nocrop: {wrong_pct: 0.68}
  a2-resnet50_ca-dif-crop: {wrong_pct: 2.38}
  a2-resnet50_ca-add-nocrop: {wrong_pct: 0.71}
  a2-resnet50_ca-add-crop: {wrong_pct: 0.64}

# The trial simulations of the selected cell (cropped ADD, ResNet-50 with attention). The paper
# prints no table of its online metrics: the Discussion says "average online metrics between
# 91.72% and 98.65%" (the lowest and the highest of IA, wIA, IP and cIP, without saying which is
# which) and the abstract "accuracy ... above 93%" for the trial simulations.
online:
  cell: a2-resnet50_ca-add-crop
  metrics_min: 91.72
  metrics_max: 98.65
  accuracy_above: 93.0

# Table "Delays of the final predicted labels in relation to the respective GT labels" and the
# sentence that names the two trials: "trial A) participant 11 performs a TL at 0.5m/s (lowest
# gait speed); trial B) participant 15 performs a TR at 1m/s (fastest gait speed)". Delays in
# circuit order (stop -> walk, walk -> turn, turn -> walk, walk -> stop); negative = early.
trials:
  A:
    participant: 11
    turn: left
    speed_mps: 0.5
    delays_s: {walk: 1.80, turn: 0.80, walk_after_turn: 0.00, stop: -0.67}
  B:
    participant: 15
    turn: right
    speed_mps: 1.0
    delays_s: {walk: 0.20, turn: -0.20, walk_after_turn: 0.27, stop: 0.27}
