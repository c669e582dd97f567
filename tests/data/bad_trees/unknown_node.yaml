tree:
  type: Sequence
  children:
    - type: Percieve
    - type: Success
