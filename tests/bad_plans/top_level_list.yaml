# expect: top_level_list.yaml: a plan must be a mapping
- name: a
- name: b
