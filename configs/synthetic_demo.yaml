# The embedded default of `pseudostereo train` (no arguments), written out: the tiny model on synthetic
# scenes with preset g, a few minutes on a 2-core CPU. `pseudostereo train --config configs/synthetic_demo.yaml`
# runs exactly the same job (tests/test_trainer.py checks that they are equal).
model:
  name: tiny
  kwargs: {max_disp: 32}          # 64x128 scenes have disparities up to W/4 = 32 px
data:
  name: synthetic
  kwargs: {n: 4000, seed: 0, size: [64, 128]}
  crop: [48, 96]
  margin: 32
  workers: 1
framework:
  preset: g
  real_pairs_steps: 200           # the authors' 500 of a long run; here over a quarter of the run
loss:
  smooth_ramp_steps: 400
  smooth_end: 0.1
optim:
  lr: 1.0e-3                      # a 0.4 M-parameter model from scratch in 700 steps
  min_lr: 1.0e-4
train:
  steps: 700
  batch_size: 8
  log_every: 50
  image_every: 200
  ckpt_every: 350
  threads: 1                      # one compute thread + one data worker on a 2-core machine
eval:
  dataset: synthetic
  kwargs: {n: 16, seed: 1000003, size: [64, 128]}   # held-out scenes: another seed than training
  before_after: true
