# bad YAML: an unclosed flow mapping
tree:
  type: Sequence
  children:
    - {type: Perceive, name: "look"
    - type: Success
