# expect: malformed_yaml.yaml:4:
name: broken
target: {h_mag: 8
datasets: []
