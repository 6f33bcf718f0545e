# nothing here

# expect: the spec is empty
