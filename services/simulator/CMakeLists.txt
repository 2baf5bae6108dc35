# simulator service
