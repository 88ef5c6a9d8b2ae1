# ACE-map dataset (mlnav/data/generate.py): heightmaps the rover perceives at sampled poses on
# synthetic terrains, labelled with the 8-heading ACE map computed on that perceived map.
# Counts are set by the scale group (conf/scale/); the paper's: 1,500 terrains, 12,000 pairs,
# 9,500 train / 2,500 validation.
out_dir: data/dataset
seed: 0                 # base seed; terrain i draws seed SeedSequence([seed, i]) (stored)
n_terrains: 24
n_pairs: 192
n_val_pairs: 40         # validation terrains are disjoint from training terrains
# Rover-centric, world-aligned crop: covers every pose of the default path tree (6 m ahead
# in any of 14 headings, plus the rover's 1.6 m half-diagonal: 15.2 m) and is divisible by 32
# for the CNN encoders. crop_size * terrain.resolution must be >= min_crop_m.
crop_size: 320
min_crop_m: 15.0
# Poses are drawn at least this far (m) inside the terrain edge so the perceived area lies on
# the terrain; a drawn pose is kept only where the rover could stand (ACE passes on the true
# terrain), as during a real drive; after pose_tries failures the last draw is kept.
edge_margin_m: 10.0
pose_tries: 30
# The local map fuses the view at the pose over earlier views taken this far behind it on a
# straight approach (m): a rover never stands on ground it has not seen, as one view alone
# would suggest (its min_range hole). ENav drives ~1 m between planning stops.
approach_views_m: [2.0]
approach_view_range_m: 5.0   # those earlier views only need to cover the ground near the pose
pairs_per_shard: 32     # whole terrains per shard; a shard is the unit of work and of resume
workers: 2              # local process pool (0 or 1 = in-process)
compression: lzf        # lzf: fast enough to keep up with ACE; gzip for smaller files
# Shards of another config (or code version) in out_dir: error, or restart (delete them;
# what dvc repro passes). Finished shards of this config are always kept (resume).
on_config_change: error
