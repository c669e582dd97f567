tree:
  type: Retry
  num_failures: 2
  children:
    - type: Success
    - type: Failure
