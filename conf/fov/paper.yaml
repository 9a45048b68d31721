# The paper's local field of view: H_l = W_l = 15, N_t = 3 stacked frames, a moving obstacle shown as 2
# in the view channel (free 0, static 1). Every value is the schema's default:
# hybridnav/config.py::FovSettings documents each key and why moving_value is 2.
