# The demo scale refines with the default settings.
defaults:
  - default
