"""Device code for warp-cloth: Warp kernels and functions only, one module per physics concern.

Installed as ``warp_cloth.kernels``. Nothing here imports host-side warp-cloth code.
"""
