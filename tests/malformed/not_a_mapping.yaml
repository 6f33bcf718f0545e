- 1
- 2
# expect: must be a mapping
