tree:
  type: Sequence
  children:
    - type: Perceive
      blackboard:
        observaton: /bed/obs
