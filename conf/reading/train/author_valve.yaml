# @package _global_
# reading=author_valve: nothing to set for training beyond the valve keys of conf/reading/author_valve.yaml.
{}
