# The paper's setting: ResNet-50 at 256 px, BiFPN 256 x 2, every component of the
# head model: FLAME 2020's 300 identity / 100 expression components when given FLAME
# (model.head_model=flame:PATH model.assets=DIR), the open model's 120 / 52 otherwise.
name: paper
model:
  encoder: resnet50
  image_size: 256
  feature_size: 256
  bifpn_blocks: 2
  head_model: open      # flame:PATH with assets: DIR for FLAME
  # the release's network (the defaults are the shipped mobile network's): the
  # camera-frame rotation from the shared parameter head, the heads on the mean of
  # the last stage, dropout 0.3, the default heatmap initialisation
  rotation_frame: camera
  rotation_head: false
  pool_grid: 1
  head_dropout: 0.3
  heatmap_prior: null
data:
  root: data/DAD-3DHeads
  batch_size: 256
  num_workers: 8
  # the published augmentation only: the random box extension of each sample
  aug_zoom: 0
  aug_shift: 0
  aug_color: 0
loss:
  heatmap_loss: awing
optim:
  lr: 0.0001
trainer:
  max_epochs: 100
  out_dir: runs/paper
  devices: auto
  strategy: auto
