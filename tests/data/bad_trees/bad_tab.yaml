tree:
	type: Success
