# expect: empty.yaml: the plan is empty
