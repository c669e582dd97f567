# SelectPickPoint reads /bed/observation, but there is no Perceive to write it
tree:
  type: Sequence
  children:
    - type: MoveToSide
      side: bottom
    - type: SelectPickPoint
