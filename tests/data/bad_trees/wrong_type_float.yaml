tree:
  type: Sequence
  children:
    - type: CheckCoverage
      threshold: high
