from mocapdb.launch import main

main()
