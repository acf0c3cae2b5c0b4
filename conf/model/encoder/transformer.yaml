# @package model.net.encoder
_target_: ustar.nn.encoders.TransformerEncoder
d_model: 64
heads: 4
layers: 2
dim_feedforward: 128
