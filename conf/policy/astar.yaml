# Follow the static A* guidance P_g; blind to moving obstacles. The default policy: its name is the
# schema's default (hybridnav/config.py::PolicySettings).
