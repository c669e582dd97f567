# A file of sub-trees only: validated as templates.
subtrees:
  look_and_pick:
    args: [{strategy: random}]
    tree:
      type: Sequence
      children:
        - type: Perceive
        - type: SelectPickPoint
          strategy: "${strategy}"
