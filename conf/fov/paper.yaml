# Local field of view H_l = W_l = size (odd), and N_t = stack frames of history.
size: 15
stack: 3
# View-channel value of a moving obstacle (free 0, static 1). The paper does not fix the values;
# -1 keeps moving obstacles apart from walls, 2 makes them "more blocked than a wall", so that what a
# network learns about walls (a positive input ahead: do not step there) carries over to obstacles.
moving_value: -1.0
