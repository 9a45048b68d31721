# Plain files through torchrl.record.loggers.CSVLogger, no TensorBoard needed to read them:
# <run>/csv/scalars/<tag>.csv ("step,value" lines, e.g. csv/scalars/eval/success_rate.csv),
# <run>/csv/texts/config0.txt (the resolved config) and <run>/csv/images/<tag>_<step>.png (eval episodes).
defaults:
  - optional /schema/logger@_here_: csv  # hybridnav/config.py::CSVSettings
  - _self_

name: csv
