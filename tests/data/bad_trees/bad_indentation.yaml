tree:
  type: Sequence
  children:
    - type: Success
   - type: Failure
