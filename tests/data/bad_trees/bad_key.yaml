tree:
  type: MeasureCoverage
  blackboard: {coverage: bed/coverage}
