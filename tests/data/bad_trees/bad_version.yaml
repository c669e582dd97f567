version: 2
tree:
  type: Success
