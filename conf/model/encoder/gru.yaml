# @package model.net.encoder
name: gru
hidden: 128
layers: 1
