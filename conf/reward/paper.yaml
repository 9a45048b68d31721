# Eq. 1 of the paper with the section IV.A constants. Every value is the schema's default:
# hybridnav/config.py::RewardSettings documents each key.
