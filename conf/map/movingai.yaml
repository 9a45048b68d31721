# A fixed real map in MovingAI octile format; start/goal/obstacles are drawn per world. The size is read
# from the file; pooling as map=random (hybridnav/config.py::MapSettings).
kind: movingai
path: ???
height: null
width: null
static_density: null
