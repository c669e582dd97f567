run:
  strategy: random
  strategies:
    random: {margin: 3}
tree:
  type: Success
