tree:
  type: Selector
  children: []
