# Local field of view H_l = W_l = size (odd), and N_t = stack frames of history.
size: 15
stack: 3
