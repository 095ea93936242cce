# The window every model sees (docs/design.md §4); schema and defaults: aermani.models.base.WindowConfig.
defaults:
  - _schema
  - _self_
