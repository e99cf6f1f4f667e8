# No disturbance anywhere.
name: none
