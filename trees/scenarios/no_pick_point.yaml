# The strategy finds no pick point (the blanket's corner is hidden from the head camera): no grasp
# is ever tried, each attempt records the strategy's reason, and both sides are given up.
version: 1
name: a strategy that finds no pick point
tree: ../bed_making.yaml
strategy: oracle
driver:
  observations: [{corner: hidden}]
expect:
  status: SUCCESS
  attempts: {bottom: 4, top: 4}
  covered: {bottom: false, top: false}
  failure: {node: SelectPickPoint, reason: no_pick_point, detail: corner hidden}
  actions: [move bottom, move top]     # no grasp_pull
