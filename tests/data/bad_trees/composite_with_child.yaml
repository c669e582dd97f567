tree:
  type: Sequence
  child:
    type: Success
