# Every grasp lands but the blanket never covers the side: each side is given up after its 4th
# attempt, and giving up does not fail the rollout.
version: 1
name: a side given up after four attempts
tree: ../bed_making.yaml
strategy: oracle
driver:
  outcomes: [success]
  coverage: [0.6]                # the coverage never rises
expect:
  status: SUCCESS
  attempts: {bottom: 4, top: 4}
  covered: {bottom: false, top: false}
  failure: {node: CheckCoverage, reason: not_covered}
  actions: [move bottom, grasp_pull, grasp_pull, grasp_pull, grasp_pull,
            move top, grasp_pull, grasp_pull, grasp_pull, grasp_pull]
