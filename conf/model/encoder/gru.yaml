# @package model.net.encoder
_target_: ustar.nn.encoders.GRUEncoder
hidden: 128
layers: 1
