# the curated test split as the test stage (bench sensors --split test), for a commit whose zoo configs test on `test`
data:
  init_args:
    test_split: test_curated
