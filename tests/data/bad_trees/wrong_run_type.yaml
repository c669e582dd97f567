run:
  rollouts: 0
tree:
  type: Success
