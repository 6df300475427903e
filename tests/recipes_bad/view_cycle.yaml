# expect: experts.a.from
task: reach2d
experts:
  a: {from: b, conditions: []}
  b: {from: a, conditions: []}
graph: a
