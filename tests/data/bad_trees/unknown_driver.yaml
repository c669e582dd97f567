run:
  driver: sim-hrs
tree:
  type: Success
