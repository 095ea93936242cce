# accel=off: the models' own code where there is one, the reference layers and reverse process (aermani.accel.switch
# names the settings it overrides)
defaults:
  - _schema
  - _self_
mode: "off"
