tree:
  type: Sequence
  children:
    - type: Perceive
      children:
        - type: Success
