# The base never arrives at the top side: the move fails by its time limit (a driver fault), the driver
# cancels it (the robot stops) and the tree fails with the reason, sending nothing more; under `bedtask run`
# the rollout's row says `fault` and the run stops.
version: 1
name: a robot that times out while moving
tree: ../bed_making.yaml
strategy: oracle
driver:
  moves: [timeout]               # the first move the robot makes (to the top side) never finishes
  coverage: [0.6, 0.95]
expect:
  status: FAILURE
  attempts: {bottom: 1, top: 0}
  covered: {bottom: true}
  failure: {node: Move to the top side, reason: timeout}
  actions: [move bottom, move top, cancel move_to_side]
