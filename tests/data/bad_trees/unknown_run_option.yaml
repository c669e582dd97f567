run:
  driver: stub
  rollout: 3
tree:
  type: Success
