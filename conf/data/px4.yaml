# For eval.py only: a dataset converted from PX4 logs by `python -m ustar.data.px4`.
# Normalisation always comes from the model's checkpoint, never from these data (SPEC §5).
root: ???          # the converter's output folder
subsets: [px4]     # the converter's subset name (conf/px4.yaml: subset)
make: python -m ustar.data.px4 input=LOGS root=${.root}   # how it is made (hint for a missing root)
