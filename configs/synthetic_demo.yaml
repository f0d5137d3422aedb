# The embedded default of `pseudostereo train` (no arguments), written out: the tiny model on synthetic
# scenes with preset g, a few minutes on a 2-core CPU. `pseudostereo train --config configs/synthetic_demo.yaml`
# runs exactly the same job (tests/test_trainer.py checks that they are equal).
model:
  name: tiny
  kwargs: {max_disp: 64}          # 128x256 scenes have disparities up to W/4 = 64 px
data:
  name: synthetic
  kwargs: {n: 4000, seed: 0, size: [128, 256]}
  crop: [96, 192]
  margin: 32
  workers: 1
framework:
  preset: g
  real_pairs_steps: 50            # the authors' 500, scaled to a 600-step run
loss:
  smooth_ramp_steps: 300
  smooth_end: 0.1
optim:
  lr: 1.0e-3                      # a 0.4 M-parameter model from scratch in 600 steps
  min_lr: 1.0e-4
train:
  steps: 600
  batch_size: 4
  log_every: 20
  image_every: 100
  ckpt_every: 200
eval:
  dataset: synthetic
  kwargs: {n: 8, seed: 1000003, size: [128, 256]}   # held-out scenes: another seed than training
  before_after: true
