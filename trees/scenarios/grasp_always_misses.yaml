# The gripper closes on no cloth, every time: four misses per side, and the rollout still ends
# (both sides given up).
version: 1
name: a grasp that always misses
tree: ../bed_making.yaml
strategy: oracle
driver:
  outcomes: [miss]
expect:
  status: SUCCESS
  attempts: {bottom: 4, top: 4}
  covered: {bottom: false, top: false}
  failure: {node: GraspPull, reason: grasp_missed}
  actions: [move bottom, grasp_pull, grasp_pull, grasp_pull, grasp_pull,
            move top, grasp_pull, grasp_pull, grasp_pull, grasp_pull]
