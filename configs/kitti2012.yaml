# Paper setting, KITTI 2012 (Table 1): PSMNet from scratch, preset g (the final method),
# batch 8 of 256x512 crops, Adam 1e-4 with cosine annealing, lambda 0.001 -> 0.5 over 10k steps.
# Self-supervised: the images are all it uses; GT is read only by the (optional, report-only) evaluation.
# Root: --data-root DIR, or PSEUDOSTEREO_KITTI2012_ROOT.
model:
  name: psmnet
data:
  name: kitti2012
  split: training
  crop: [256, 512]
  margin: 128                     # wide generation: 640 px wide crops for a 512 px training crop
  workers: 4
framework:
  preset: g
train:
  steps: 100000                  # the paper does not state its iteration count: our choice, see docs/training.md
  batch_size: 8
  ckpt_every: 5000
eval:
  dataset: null                   # set eval.dataset=kitti2012 and eval.every=N to report EPE/D1 as it trains
