# Paper "Experimental Scenario": pick at A, place at B; every setting and its default: aermani.control.mission.MissionConfig.
# Other paths: mission=circle, mission=vertical_eight; a release in flight: mission.release_at=0.5.
defaults:
  - _schema
  - _self_
