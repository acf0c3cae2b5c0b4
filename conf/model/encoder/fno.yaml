# @package model.net.encoder
# 1-D Fourier neural operator over the history's time axis (E6-E8)
_target_: ustar.nn.encoders.FNOEncoder
width: 32
modes: 12
layers: 4
padding: 8
