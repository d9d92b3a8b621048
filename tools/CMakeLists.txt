# the avaloha command
