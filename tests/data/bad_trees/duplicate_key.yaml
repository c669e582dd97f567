tree:
  type: Retry
  num_failures: 2
  num_failures: 3
  child: {type: Success}
