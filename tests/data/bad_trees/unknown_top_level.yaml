trees:
  type: Success
