# A dataset written by `ustar.data.from_frames(frames, root=DIR)` (docs/own-data.md): as
# data=px4, on the subset from_frames writes by default.
#   python train.py experiment=E2 data=own data.root=DIR
defaults:
  - px4
  - _self_

subsets: [flights]   # ustar.data.own.DEFAULT_SUBSET
make: ustar.data.from_frames(frames, root=DIR) in Python   # how it is made (hint for a missing root)
