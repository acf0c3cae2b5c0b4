# python -m ustar.data.verify root=DIR: check a dataset folder against its manifest
defaults:
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

root: ???            # dataset folder
checksums: true      # also compare every file's SHA-256 (false: only presence)

hydra:
  output_subdir: null
  run:
    dir: .
