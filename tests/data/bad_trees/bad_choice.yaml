tree:
  type: MoveToSide
  side: left
