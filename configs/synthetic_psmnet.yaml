# PSMNet with the paper's training settings on synthetic scenes (256x512, disparities up to 128 px):
# a GPU job whose evaluation has exact GT everywhere, occlusions included (EPE, D1, occluded EPE, flanks).
model:
  name: psmnet
data:
  name: synthetic
  kwargs: {n: 20000, seed: 0, size: [256, 640]}   # 640 px wide scenes leave room for the 128 px margin
  crop: [256, 512]
  margin: 128
  workers: 4
framework:
  preset: g
train:
  steps: 20000
  batch_size: 8
  ckpt_every: 2000
eval:
  dataset: synthetic
  kwargs: {n: 50, seed: 1000003, size: [256, 512]}
  every: 2000
  before_after: true
