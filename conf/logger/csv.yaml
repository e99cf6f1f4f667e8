# CSV scalars through torchrl.record.loggers.CSVLogger (scalars/<key>.csv).
name: csv
kind: csv
project: valve_torchrl
