# judger service
