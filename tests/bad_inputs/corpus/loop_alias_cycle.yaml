# A bad loop YAML file: a list that contains itself
closed_loop: &a [*a]
type: [6d]
name_mot: [limb1_P]
