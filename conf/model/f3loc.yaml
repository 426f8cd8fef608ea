# The F3Loc-style localizer (flona.localization.F3LocLocalizer): per-column floor-plan depth, then
# matching against ray-cast tables. Light default for a 2-core CPU: ResNet-10-T from scratch, stride-16
# features. F3Loc itself: backbone=resnet50 pretrained=true (ImageNet weights: needs them downloaded).
_target_: flona.localization.F3LocLocalizer
backbone: resnet10t       # any timm model
pretrained: false
features_only: true       # false: the model's forward_features (CNN maps or ViT tokens)
feature_index: -2         # stage of a features_only backbone (-1 = last, stride 32)
num_columns: 40           # image columns with a depth each
num_bins: 128             # depth bins uniform in d^bin_exponent on [d_min, d_max] metres
d_min: 0.1
d_max: 15.0
bin_exponent: -0.2
embed_dim: 128
num_heads: 8
dropout: 0.0
lr: 1.0e-3                # Adam
weight_decay: 0.0
lr_schedule: constant     # constant (F3Loc) | cosine: decayed over the run to min_lr_ratio x lr (worse after 7 epochs here)
min_lr_ratio: 0.0
cosine_weight: 20.0       # loss = L1 + cosine_weight * (1 - cosine similarity)
bin_weight: 0.0           #   + bin_weight * cross-entropy of the bins against the label (a likelihood; 0: F3Loc's loss)
obstacle_weight: 0.0      # obstacle sensors: columns whose label is obstacle_margin metres nearer than the floor
obstacle_margin: 0.1      #   plan's wall (furniture) weigh 1 + obstacle_weight in the L1 (data.depth_map=traversability)
fov: ${oc.select:world.camera.fov,45.0}   # degrees; used when a batch or caller gives none
ray_spacing: 5.0          # degrees between the rays matched against the table (a multiple of 360 / data.table_orientations; F3Loc: 10)
num_rays: null            # odd; null = as many as the fov covers (9 at 45 deg and 5 deg apart; F3Loc: 11 at 10 deg)
matching: l1              # l1: the expected depths' ray L1 (F3Loc) | bins: the table's depths' negative log-likelihood
#                           under each column's bin distribution (per-column uncertainty; train with bin_weight > 0)
temperature: 40.0         # likelihood exp(-L1 / temperature), L1 in metres (F3Loc's value)
calibrate_temperature: true  # replace it by the value that best predicts the validation frames' poses
val_localize_frames: 256  # frames localized per validation epoch for the recall metrics (0 = off)
