# The paper's appendix: every field at its ReasonNetConfig default (256-wide decoders, ResNet-50,
# 0.25 m pillars, T_s = 4, T_l = 2, tau = 2). Meant for a GPU.
{}
