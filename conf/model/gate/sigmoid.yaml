# @package model.net.gate
# g = sigmoid(MLP(features, F, d)) in (0,1)^6; starts almost open (sigmoid(4) = 0.982)
hidden: 64
init_logit: 4.0
