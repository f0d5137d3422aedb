# Paper setting, Spring at half resolution (Table 2): PSMNet, preset g, batch 8 of 256x512 crops.
# The half-resolution option of the Spring loader goes in data.kwargs (see docs/data.md).
# Root: --data-root DIR, or PSEUDOSTEREO_SPRING_ROOT.
model:
  name: psmnet
data:
  name: spring
  split: training
  crop: [256, 512]
  margin: 128
  workers: 4
framework:
  preset: g
train:
  steps: 100000                  # the paper does not state its iteration count: our choice, see docs/training.md
  batch_size: 8
  ckpt_every: 5000
eval:
  dataset: null
