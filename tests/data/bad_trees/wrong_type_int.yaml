tree:
  type: Retry
  num_failures: four
  child:
    type: Success
