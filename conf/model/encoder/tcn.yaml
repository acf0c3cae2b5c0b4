# @package model.net.encoder
_target_: ustar.nn.encoders.TCNEncoder
hidden: 64
blocks: 4          # dilations 1 2 4 8: receptive field 1 + 2*2*15 = 61 samples >= H
kernel_size: 3
