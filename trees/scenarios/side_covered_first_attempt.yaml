# The first grasp on each side lands and the near side is covered at once.
#   bedtask test trees/bed_making.yaml --scenario trees/scenarios/side_covered_first_attempt.yaml
version: 1
name: a side covered at the first attempt
tree: ../bed_making.yaml
strategy: oracle
driver:
  outcomes: [success]
  coverage: [0.6, 0.95]          # 60 % at the start, 95 % after the first successful grasp
expect:
  status: SUCCESS
  attempts: {bottom: 1, top: 1}
  covered: {bottom: true, top: true}
  blackboard: {/bed/side: top}
  actions: [move bottom, grasp_pull, move top, grasp_pull]
