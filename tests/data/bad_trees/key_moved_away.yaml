tree:
  type: Sequence
  children:
    - type: Perceive
      blackboard: {observation: /bed/head_image}
    - type: SelectPickPoint
