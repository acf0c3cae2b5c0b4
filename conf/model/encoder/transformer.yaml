# @package model.net.encoder
name: transformer
d_model: 64
heads: 4
layers: 2
dim_feedforward: 128
