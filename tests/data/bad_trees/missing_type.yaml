tree:
  type: Sequence
  children:
    - Perceive: {}
