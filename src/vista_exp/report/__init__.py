"""Reports: results of pipeline runs in the paper's table layouts (`vista-report <run or multirun folder>`)."""
