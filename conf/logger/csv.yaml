# Plain files through torchrl.record.loggers.CSVLogger, no TensorBoard needed to read them:
# <run>/csv/scalars/<tag>.csv ("step,value" lines, e.g. csv/scalars/eval/success_rate.csv),
# <run>/csv/texts/config0.txt (the resolved config) and <run>/csv/images/<tag>_<step>.png (eval episodes).
# Every value is the schema's default: hybridnav/config.py::CSVSettings.
defaults:
  - /schema/logger@_here_: csv
  - _self_
