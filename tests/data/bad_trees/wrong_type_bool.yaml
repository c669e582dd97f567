tree:
  type: Sequence
  memory: "yes please"
  children:
    - type: Success
