tree:
  type: Retry
  num_failure: 4
  child:
    type: Success
