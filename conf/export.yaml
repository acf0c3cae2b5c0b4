# python -m ustar.export run=RUN_DIR format=onnx|torchscript [out=FILE]   (docs/api.md "Export")
# The one-step map with the normalisation inside: states, controls, wind (B, H, .) in SI
# units -> next-state mean (B, 12), and std (B, 12) for variants with a Gaussian head.
defaults:
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

run: null          # a training run folder (config.yaml + checkpoints/last.ckpt)
format: onnx       # onnx (needs pip install 'ustar[export]') or torchscript
out: null          # the file to write; null: RUN_DIR/export/onestep.onnx (.pt for torchscript)
tolerance: 1.0e-5  # the written file is rerun on a check batch and must match PyTorch to this (relative and absolute, float32)

hydra:
  output_subdir: null   # an export writes only its file
  run:
    dir: .
