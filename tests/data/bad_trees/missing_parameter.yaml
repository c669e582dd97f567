tree:
  type: Sequence
  children:
    - type: Retry
      child:
        type: Success
