# The test scale refines with the default settings.
defaults:
  - default
