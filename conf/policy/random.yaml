# Uniform random actions (seeded with eval.seed).
name: random
