run:
  strategy: oracel
tree:
  type: Success
